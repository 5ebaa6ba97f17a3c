"""``camp-cli video``: policies side by side on the same episode, in one mp4."""

from __future__ import annotations

import click


@click.command()
@click.option("--task", "task_id", required=True, help="A Memory-T-Bench task id.")
@click.option("--policy", "policies", multiple=True, required=True, metavar="NAME=FOLDER",
              help="A saved policy and its label, left to right (repeat).")
@click.option("--seed", default=1_000_000, show_default=True, type=int,
              help="Episode seed (the evaluation's seeds start at 1,000,000).")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The mp4 to write.")
@click.option("--size", default=384, show_default=True, type=int, help="Panel size in px.")
def video(task_id: str, policies: tuple[str, ...], seed: int, out: str, size: int) -> None:
    """Roll each policy out from the same reset and write them side by side (the progress the
    policies must remember is marked: finished regions, tried tracks)."""
    from camp.evaluation.video import side_by_side

    named = {}
    for spec in policies:
        if "=" not in spec:
            raise click.BadParameter(f"{spec!r} is not NAME=FOLDER", param_hint="--policy")
        name, folder = spec.split("=", 1)
        named[name] = folder
    results = side_by_side(named, task_id, seed, out, size=size)
    for name, r in results.items():
        click.echo(f"{name}: {'success' if r.success else (r.failure or 'time-out')} "
                   f"after {r.steps} steps")
    click.echo(f"wrote {out}")
