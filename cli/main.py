"""The ``camp-cli`` entry point: one click group, one module per command."""

from __future__ import annotations

import os

import click

from cli import RESUME_HINT
from cli.bench import bench
from cli.collect import collect
from cli.curve import curve
from cli.eval import eval_cmd
from cli.export import export
from cli.fit_gap import fit_gap
from cli.probe import handover, probe, probe_compare
from cli.replay import replay
from cli.train import train
from cli.video import video


class _Group(click.Group):
    """Bad input (a ValueError or a missing file from camp) prints its message, which names the
    fix, instead of a traceback; ``CAMP_DEBUG=1`` keeps the traceback. A stop (Ctrl-C, SIGTERM)
    prints where a training's state was saved and the command's resume hint, and exits 130."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except (ValueError, FileNotFoundError) as e:
            if os.environ.get("CAMP_DEBUG"):
                raise
            raise click.ClickException(f"{e}\n(CAMP_DEBUG=1 shows the traceback)") from e
        except KeyboardInterrupt as e:  # a training saves its state first (camp.train_state)
            hint = ctx.meta.get(RESUME_HINT)
            click.echo(f"\n{e or 'interrupted'}" + (f"\n{hint}" if hint else ""), err=True)
            raise SystemExit(130) from None


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="camp-robot")
def cli() -> None:
    """CAMP: collect demonstrations, train memory policies, evaluate and replay them."""


@cli.command()
@click.option("--maniskill", is_flag=True,
              help="List ManiSkill's own registered tasks instead (every one works with "
                   "camp-cli; * marks those with a motion-planning expert for collect).")
def tasks(maniskill: bool) -> None:
    """List the task ids of every benchmark installed here."""
    from camp.envs import all_task_ids, is_project_task

    if maniskill:
        from camp.maniskill.stock import motion_planning_solutions, registered_ids

        planned = motion_planning_solutions()
        for task_id in registered_ids():
            if not is_project_task(task_id):
                click.echo(f"{task_id}{' *' if task_id in planned else ''}")
        return
    for task_id in all_task_ids():
        click.echo(task_id)


cli.add_command(collect)
cli.add_command(curve)
cli.add_command(eval_cmd)
cli.add_command(export)
cli.add_command(handover)
cli.add_command(probe)
cli.add_command(fit_gap)
cli.add_command(probe_compare)
cli.add_command(bench)
cli.add_command(replay)
cli.add_command(train)
cli.add_command(video)

if __name__ == "__main__":
    cli()
