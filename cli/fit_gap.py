"""``camp-cli fit-gap``: a head's loss on its training demonstrations against held-out ones
(:mod:`camp.evaluation.generalization`)."""

from __future__ import annotations

import click


@click.command("fit-gap")
@click.option("--policy", "policy_dirs", required=True, multiple=True,
              type=click.Path(exists=True, file_okay=False),
              help="A saved CAMP or Diffusion Policy model (repeatable: every one is measured on "
                   "the same steps and noise draws).")
@click.option("--demos", required=True, type=click.Path(exists=True, dir_okay=False),
              help="The demonstrations the policies were trained on.")
@click.option("--held-out", "held_out", required=True,
              type=click.Path(exists=True, dir_okay=False),
              help="Demonstrations of the same task no policy was trained on (camp-cli collect "
                   "with a --seed far from the training seeds, e.g. 500000).")
@click.option("--episodes", type=click.IntRange(min=1), default=60, show_default=True,
              help="Use the first N demonstrations of each file.")
@click.option("--draws", type=click.IntRange(min=1), default=8, show_default=True,
              help="Noise draws per step.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the noise draws.")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write a JSON report.")
def fit_gap(policy_dirs: tuple[str, ...], demos: str, held_out: str, episodes: int, draws: int,
            seed: int, out: str | None) -> None:
    """Head loss on training against held-out demonstrations: does a model fit them by heart?"""
    from pathlib import Path

    from camp.base import load
    from camp.data import load_dataset
    from camp.evaluation.generalization import fit_gap as measure
    from camp.evaluation.generalization import fit_gap_summary, format_fit_gaps
    from camp.evaluation.memory_probe import write_json

    train_ds = load_dataset(demos, episodes=episodes)
    held_ds = load_dataset(held_out, episodes=episodes)
    if train_ds.env_id and held_ds.env_id and train_ds.env_id != held_ds.env_id:
        raise click.BadParameter(f"--held-out holds {held_ds.env_id} demonstrations, --demos "
                                 f"{train_ds.env_id}: give both of the same task",
                                 param_hint="--held-out")
    train_eps, held_eps = list(train_ds), list(held_ds)
    rows, width = [], max(len(Path(p).name) for p in policy_dirs)
    for path in policy_dirs:
        rows.append(measure(load(path, device="cpu"), train_eps, held_eps, draws, seed,
                            name=Path(path).name))
        table = format_fit_gaps(rows[-1:], width).splitlines()
        click.echo("\n".join(table if len(rows) == 1 else table[1:]))
    if out:
        write_json({"demos": demos, "held_out": held_out, "episodes": episodes,
                    **fit_gap_summary(rows)}, out)
        click.echo(f"wrote {out}")
