"""``camp-cli eval``: roll a saved policy out on evaluation seeds and score it."""

from __future__ import annotations

import click


@click.command("eval")
@click.option("--task", "task_id", required=True,
              help="Task id, e.g. MemoryT/MultiGoals-v0 or a ManiSkill id such as PickCube-v1.")
@click.option("--policy", "policy_dir", type=click.Path(exists=True, file_okay=False), required=True,
              help="Folder of a saved policy (camp-cli train --out).")
@click.option("--episodes", type=click.IntRange(min=1), default=50, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True,
              help="Evaluation seeds are 1,000,000 + seed + i (disjoint from demo seeds).")
@click.option("--obs-mode", default=None,
              help="Observation mode (default: the one the policy was trained on, else "
                   "state).")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="results.json")
@click.option("--video", "video_dir", type=click.Path(file_okay=False), default=None,
              help="Write mp4s of the first episodes here.")
@click.option("--videos", "n_videos", type=int, default=3, show_default=True)
@click.option("--num-envs", "--workers", "num_envs", type=click.IntRange(min=1), default=1,
              show_default=True,
              help="Environments in parallel, one process each with its own copy of the "
                   "policy; the results are those of --num-envs 1, episode for episode.")
@click.option("--demos", type=click.Path(exists=True, dir_okay=False), default=None,
              help="The training demos: their seeds are checked to be disjoint.")
@click.option("--max-steps", type=click.IntRange(min=1), default=None,
              help="Episode limit instead of the task's registered one (for analysis; the "
                   "benchmark's numbers use the registered limit).")
@click.option("--ignore-terminations", is_flag=True,
              help="ManiSkill tasks: run every episode to the time limit (ManiSkill's "
                   "evaluation convention), so that success_at_end means the final state.")
@click.option("--allow-other-task", is_flag=True,
              help="Evaluate a policy whose checkpoint records another task.")
@click.option("--quiet", is_flag=True)
def eval_cmd(task_id: str, policy_dir: str, episodes: int, seed: int, obs_mode: str | None,
             out: str | None, video_dir: str | None, n_videos: int, num_envs: int,
             demos: str | None, max_steps: int | None, ignore_terminations: bool,
             allow_other_task: bool, quiet: bool) -> None:
    """Evaluate a policy: success rate with a 95% interval, per-episode results."""
    from camp.evaluation.bench import progress_cell
    from camp.evaluation.rollouts import summarize_progress
    from camp.base import trained_obs_mode
    from camp.data import load_dataset
    from camp.envs import same_task
    from camp.evaluation import evaluate_policy

    exclude = None
    if demos:
        ds = load_dataset(demos)
        if ds.env_id is not None and not same_task(ds.env_id, task_id):
            raise click.UsageError(f"{demos} holds demonstrations of {ds.env_id}, not "
                                   f"{task_id}: pass the demos of {task_id}")
        exclude = [ep.seed for ep in ds]
    obs_mode = obs_mode or trained_obs_mode(policy_dir) or "state"
    env_kwargs = {"ignore_terminations": True} if ignore_terminations else {}
    try:
        res = evaluate_policy(policy_dir, task_id, episodes=episodes, seed=seed, obs_mode=obs_mode,
                              env_kwargs=env_kwargs, video_dir=video_dir, n_videos=n_videos,
                              num_envs=num_envs, exclude_seeds=exclude, progress=not quiet,
                              out=out, max_episode_steps=max_steps,
                              allow_other_task=allow_other_task)
    except (ValueError, TypeError) as e:
        raise click.ClickException(str(e)) from e
    lo, hi = res.ci95
    d = res.to_dict()
    click.echo(f"{task_id}: success {100 * res.success_rate:.1f}% "
               f"(95% CI {100 * lo:.1f}-{100 * hi:.1f}) over {len(res.episodes)} episodes, "
               f"success_once {100 * d['success_once']:.1f}%, success_at_end "
               f"{100 * d['success_at_end']:.1f}%, mean length {res.mean_steps:.0f}"
               + (f"; wrote {out}" if out else ""))
    progress = progress_cell(summarize_progress(res.episodes))
    if progress != "-":
        click.echo(f"  progress: {progress}")
