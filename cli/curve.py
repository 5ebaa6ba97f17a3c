"""``camp-cli curve``: evaluate training runs' snapshots and plot their learning curves."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.option("--task", "task_id", required=True, help="Task to evaluate on.")
@click.option("--run", "runs", multiple=True, required=True,
              help="A run folder trained with --snapshot-every (repeat for several runs; "
                   "NAME=FOLDER names its line; runs given the same NAME are one recipe's "
                   "training seeds, drawn as one line pooled step by step).")
@click.option("--episodes", default=50, show_default=True, type=int)
@click.option("--seed", default=0, show_default=True, type=int,
              help="Evaluation seeds start at 1,000,000 + this (the same for every snapshot).")
@click.option("--every", default=1, show_default=True, type=click.IntRange(min=1),
              help="Evaluate every k-th snapshot (and always the last).")
@click.option("--pool", is_flag=True, help="Also draw the runs pooled step by step (training "
              "seeds of one recipe).")
@click.option("--workers", default=1, show_default=True, type=int)
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="Output stem: writes OUT.json, OUT.md and OUT.png.")
@click.option("--title", default="", help="Plot title.")
@click.option("--quiet", is_flag=True)
def curve(task_id: str, runs: tuple[str, ...], episodes: int, seed: int, every: int, pool: bool,
          workers: int, out: str, title: str, quiet: bool) -> None:
    """Learning curves: success and mean max coverage against head steps and CPU minutes.

    Snapshots already evaluated with the same settings are not evaluated again, so the command
    can be rerun while the trainings go on.
    """
    from camp.evaluation.curves import evaluate_snapshots, pooled, write_curves

    by_name: dict[str, list[str]] = {}
    for spec in runs:
        name, _, folder = spec.partition("=") if "=" in spec else ("", "", spec)
        if not Path(folder).is_dir():
            raise click.BadParameter(f"{folder} is not a run folder", param_hint="--run")
        by_name.setdefault(name or Path(folder).name, []).append(folder)
    curves, plotted = {}, []
    for name, folders in by_name.items():
        seeds = {}
        for folder in folders:
            line = name if len(folders) == 1 else f"{name} ({Path(folder).name})"
            seeds[line] = evaluate_snapshots(folder, task_id, episodes=episodes, seed=seed,
                                             workers=workers, every=every,
                                             progress=not quiet)
            last = seeds[line][-1]
            click.echo(f"{line}: {len(seeds[line])} points, last at step {last['step']}: "
                       f"success {100 * last['success_rate']:.0f}% after "
                       f"{last['cpu_minutes']:.0f} CPU min")
        curves.update(seeds)
        if len(folders) > 1:  # one recipe's training seeds: one pooled line is drawn
            curves[f"{name}, {len(folders)} runs pooled"] = pooled(list(seeds.values()))
            plotted.append(f"{name}, {len(folders)} runs pooled")
        else:
            plotted.append(name)
    if pool and len(curves) > 1:
        curves["pooled"] = pooled([curves[n] for n in plotted])
        plotted.append("pooled")
    paths = write_curves(curves, out, title or task_id, plotted=plotted)
    click.echo(f"wrote {paths['json']}, {paths['md']}, {paths['png']}")
