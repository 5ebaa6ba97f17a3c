"""``camp-cli collect``: expert demonstrations into the project's dataset format."""

from __future__ import annotations

import click


@click.command()
@click.option("--task", "task_id", required=True, help="Task id, e.g. MemoryT/MultiGoals-v0.")
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True,
              help="Successful episodes to keep.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="First reset seed; attempt i uses seed + i.")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Output FILE.h5.")
@click.option("--obs-mode", default="state", show_default=True,
              help="Observation mode to record (state, keypoints, pixels, pixels_agent_pos; rgb for ManiSkill).")
@click.option("--max-attempts", type=click.IntRange(min=1), default=None,
              help="Stop after this many attempts (default 2 * episodes + 20).")
@click.option("--action-noise", type=click.FloatRange(min=0.0), default=0.0, show_default=True,
              help="DART-style noise on the executed actions, as a fraction of the action range "
                   "(0.02 is ~10 px on Push-T); the expert's own actions are kept as labels.")
@click.option("--control-mode", default=None,
              help="ManiSkill control mode of a stock ManiSkill task (default pd_joint_pos, what "
                   "its motion planner emits; pd_ee_pose works too).")
@click.option("--max-steps", type=click.IntRange(min=1), default=None,
              help="Episode limit instead of the task's default.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Processes running the expert (one env each); the file is the same as with 1.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def collect(task_id: str, episodes: int, seed: int, out: str, obs_mode: str,
            max_attempts: int | None, action_noise: float, control_mode: str | None,
            max_steps: int | None, workers: int, quiet: bool) -> None:
    """Collect expert demonstrations; only successful episodes are kept."""
    from camp.evaluation.demos import collect_demonstrations

    if not out.endswith(".h5"):
        raise click.BadParameter("must end in .h5 (a .json is written beside it)", param_hint="--out")
    env_kwargs = {}
    if control_mode is not None:
        env_kwargs["control_mode"] = control_mode
    if max_steps is not None:
        env_kwargs["max_episode_steps"] = max_steps
    try:
        summary = collect_demonstrations(task_id, episodes, seed, out, obs_mode=obs_mode,
                                         max_attempts=max_attempts, progress=not quiet,
                                         action_noise=action_noise, env_kwargs=env_kwargs,
                                         workers=workers)
    except (ValueError, RuntimeError) as e:
        raise click.ClickException(str(e)) from e
    click.echo(f"wrote {summary.successes} episodes to {summary.path} "
               f"(expert: {summary.successes}/{summary.attempts} successful attempts, "
               f"{100 * summary.success_rate:.0f}%)")
