"""``camp-cli replay``: re-run a recorded episode through the simulator (teleop-style replay)."""

from __future__ import annotations

import click


@click.command()
@click.option("--demos", type=click.Path(exists=True, dir_okay=False), required=True,
              help="A demonstration FILE.h5.")
@click.option("--episode", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--video", type=click.Path(dir_okay=False), default=None, help="Write an mp4 here.")
@click.option("--fps", type=int, default=10, show_default=True)
def replay(demos: str, episode: int, video: str | None, fps: int) -> None:
    """Replay one episode step by step and check it reproduces the recorded states exactly."""
    from camp.data import DatasetError
    from camp.evaluation.demos import replay_episode

    try:
        r = replay_episode(demos, episode, video=video, fps=fps, progress=True)
    except (DatasetError, IndexError, ValueError) as e:
        raise click.ClickException(str(e)) from e
    verdict = "exact" if r.exact else (f"DIVERGED at step {r.first_divergence} "
                                       f"(max state error {r.max_state_error:.3g})")
    click.echo(f"episode {r.episode}: {r.steps} steps, replay {verdict}, "
               f"success {r.success} (recorded {r.recorded_success})"
               + (f", video {r.video}" if r.video else ""))
    if not r.exact:
        raise SystemExit(1)
