"""``camp-cli export``: a trained policy as a small folder to ship (inference weights only)."""

from __future__ import annotations

import click


@click.command()
@click.option("--policy", "policy_dir", required=True, type=click.Path(exists=True, file_okay=False),
              help="A saved policy or a run folder holding checkpoint/.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Folder to write.")
def export(policy_dir: str, out: str) -> None:
    """Save a policy without its training weights and history; it acts exactly the same."""
    from camp.base import load

    est = load(policy_dir)
    est.save(out, inference_only=True)
    click.echo(f"wrote {out}")
