"""The ``camp-cli`` entry point: one click group, one module per command."""

from __future__ import annotations

import click

from cli.bench import bench
from cli.collect import collect
from cli.eval import eval_cmd
from cli.replay import replay
from cli.train import train


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="camp-robot")
def cli() -> None:
    """CAMP: collect demonstrations, train memory policies, evaluate and replay them."""


@cli.command()
def tasks() -> None:
    """List the task ids of every benchmark installed here."""
    from camp.envs import all_task_ids

    for task_id in all_task_ids():
        click.echo(task_id)


cli.add_command(collect)
cli.add_command(eval_cmd)
cli.add_command(bench)
cli.add_command(replay)
cli.add_command(train)

if __name__ == "__main__":
    cli()
