"""``camp-cli eval``: roll a saved policy out on evaluation seeds and score it."""

from __future__ import annotations

import click


@click.command("eval")
@click.option("--task", "task_id", required=True, help="Task id, e.g. MemoryT/MultiGoals-v0.")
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
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Rollout processes.")
@click.option("--demos", type=click.Path(exists=True, dir_okay=False), default=None,
              help="The training demos: their seeds are checked to be disjoint.")
@click.option("--max-steps", type=click.IntRange(min=1), default=None,
              help="Episode limit instead of the task's registered one (for analysis; the "
                   "benchmark's numbers use the registered limit).")
@click.option("--quiet", is_flag=True)
def eval_cmd(task_id: str, policy_dir: str, episodes: int, seed: int, obs_mode: str | None,
             out: str | None, video_dir: str | None, n_videos: int, workers: int,
             demos: str | None, max_steps: int | None, quiet: bool) -> None:
    """Evaluate a policy: success rate with a 95% interval, per-episode results."""
    from camp.data import load_dataset
    from camp.evaluation import evaluate_policy
    from camp.base import trained_obs_mode

    exclude = [ep.seed for ep in load_dataset(demos)] if demos else None
    obs_mode = obs_mode or trained_obs_mode(policy_dir) or "state"
    try:
        res = evaluate_policy(policy_dir, task_id, episodes=episodes, seed=seed, obs_mode=obs_mode,
                              video_dir=video_dir, n_videos=n_videos, workers=workers,
                              exclude_seeds=exclude, progress=not quiet, out=out,
                              max_episode_steps=max_steps)
    except (ValueError, TypeError) as e:
        raise click.ClickException(str(e)) from e
    lo, hi = res.ci95
    click.echo(f"{task_id}: success {100 * res.success_rate:.1f}% "
               f"(95% CI {100 * lo:.1f}-{100 * hi:.1f}) over {len(res.episodes)} episodes, "
               f"mean length {res.mean_steps:.0f}" + (f"; wrote {out}" if out else ""))
