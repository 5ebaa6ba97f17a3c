"""Evaluating a policy by rollouts: success rate with a confidence interval, per-episode records.

Evaluation seeds are disjoint from demonstration seeds by construction: demonstrations are
collected from small seeds (``seed, seed + 1, ...``), evaluation starts at
:data:`EVAL_SEED_OFFSET` ``+ seed``; pass ``exclude_seeds`` (the demo seeds) to have it checked.
A policy is anything with ``reset()`` and ``act(obs) -> action``, or an estimator with
``as_policy()``, or the path of a saved estimator.

Serial and parallel evaluation (``num_envs``) share the per-episode bookkeeping,
:func:`rollout`: a parallel evaluation runs the same episodes, each in one of ``num_envs``
processes, and gives the same :class:`EpisodeResult` s.
"""

from __future__ import annotations

import inspect
import json
import math
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from camp import envs
from camp.data import versions
from camp.evaluation.video import annotate, write_video
from camp.progress import progress_bar

EVAL_SEED_OFFSET = 1_000_000


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a success rate (sound at 0% and 100%, unlike the normal one)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # at 0 and n successes the bound is exactly 0 or 1; the floating-point sum misses it by
    # 1e-16, which made a 100% bar's upper error negative (matplotlib refuses to draw it)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


def difference_interval(successes_a: int, n_a: int, successes_b: int, n_b: int,
                        z: float = 1.959964) -> tuple[float, float]:
    """95% interval of the difference of two success rates, a - b (Newcombe's hybrid score
    method, built from the two Wilson intervals): it stays inside [-1, 1] and is sound near 0%
    and 100%, where the normal approximation's is not. Whether it holds 0 decides if one policy
    is ahead of another on that task."""
    if n_a == 0 or n_b == 0:
        return (-1.0, 1.0)
    p_a, p_b = successes_a / n_a, successes_b / n_b
    lo_a, hi_a = wilson_interval(successes_a, n_a, z)
    lo_b, hi_b = wilson_interval(successes_b, n_b, z)
    d = p_a - p_b
    return (max(-1.0, d - math.sqrt((p_a - lo_a) ** 2 + (hi_b - p_b) ** 2)),
            min(1.0, d + math.sqrt((hi_a - p_a) ** 2 + (p_b - lo_b) ** 2)))


def contrast_interval(d_a: float, ci_a: tuple[float, float], d_b: float,
                      ci_b: tuple[float, float]) -> tuple[float, float]:
    """95% interval of a difference of two differences, ``d_a - d_b`` (for example CAMP's rise
    with more demos minus DP's), from each difference's own interval (Zou and Donner's MOVER:
    the distances from each estimate to its bounds combine as independent errors). Sound where
    :func:`difference_interval` is, which a normal approximation of four rates is not near 0%."""
    (lo_a, hi_a), (lo_b, hi_b) = ci_a, ci_b
    d = d_a - d_b
    return (max(-2.0, d - math.sqrt((d_a - lo_a) ** 2 + (hi_b - d_b) ** 2)),
            min(2.0, d + math.sqrt((hi_a - d_a) ** 2 + (d_b - lo_b) ** 2)))


@dataclass
class EpisodeResult:
    """One evaluation episode. ``progress`` holds how far it got, where the task measures it
    (both benchmarks: ``env.unwrapped.progress()``): per measure ``<name>_max`` over the episode
    and ``<name>_final`` at its end (``coverage_max``, ``goals_done_final``, ``near_wall_final``,
    ...), and ``final_block_poses``; a T 2% short of the goal and a T pinned in a corner are
    both failures, and these tell them apart."""

    seed: int
    success: bool
    steps: int
    failure: str | None = None
    success_once: bool = False
    success_at_end: bool = False
    video: str | None = None
    progress: dict = field(default_factory=dict)


#: ``EvalResult.to_dict()["progress"]``: the per-episode measures averaged, and these shares
COVERAGE_NEAR_SUCCESS = 0.90


def summarize_progress(episodes: list[EpisodeResult]) -> dict[str, float]:
    """Means over episodes of every numeric progress measure, plus (where the task has a
    coverage) ``success_coverage_0.9``: the share of episodes whose coverage exceeded 0.90."""
    keys = sorted({k for e in episodes for k, v in e.progress.items()
                   if isinstance(v, (int, float))})
    out = {k: float(np.mean([e.progress[k] for e in episodes if k in e.progress])) for k in keys}
    if "coverage_max" in out:
        out[f"success_coverage_{COVERAGE_NEAR_SUCCESS:g}"] = float(np.mean(
            [e.progress.get("coverage_max", 0.0) > COVERAGE_NEAR_SUCCESS for e in episodes]))
    return out


class _Progress:
    """Running max and final value of an env's ``progress()`` measures over an episode."""

    def __init__(self, env) -> None:
        self.u = env.unwrapped
        self.fn = getattr(self.u, "progress", None)
        self.best: dict[str, float] = {}
        self.last: dict[str, float] = {}

    def update(self) -> None:
        if self.fn is None:
            return
        self.last = {k: float(v) for k, v in self.fn().items()}
        for k, v in self.last.items():
            self.best[k] = max(self.best.get(k, -math.inf), v)

    def result(self) -> dict:
        if self.fn is None:
            return {}
        out = {f"{k}_max": v for k, v in self.best.items()}
        out.update({f"{k}_final": v for k, v in self.last.items()})
        if hasattr(self.u, "_block_poses"):
            out["final_block_poses"] = [[float(v) for v in p] for p in self.u._block_poses()]
        return out


@dataclass
class EvalResult:
    """What :func:`evaluate_policy` returns and writes as JSON."""

    env_id: str
    success_rate: float
    ci95: tuple[float, float]
    mean_steps: float
    episodes: list[EpisodeResult]
    config: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ci95"] = list(self.ci95)
        d["n_episodes"] = len(self.episodes)
        d["n_success"] = int(sum(e.success for e in self.episodes))
        n = max(len(self.episodes), 1)
        # ManiSkill's convention: success at any step, and success at the final step
        d["success_once"] = sum(e.success_once for e in self.episodes) / n
        d["success_at_end"] = sum(e.success_at_end for e in self.episodes) / n
        failures: dict[str, int] = {}
        for e in self.episodes:
            if e.failure:
                failures[e.failure] = failures.get(e.failure, 0) + 1
        d["failures"] = failures
        d["progress"] = summarize_progress(self.episodes)
        return d

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=2))
        return path


def _as_rollout_policy(policy: Any) -> Any:
    if isinstance(policy, (str, Path)):
        from camp.base import load as load_estimator

        policy = load_estimator(policy)
    if hasattr(policy, "as_policy"):
        return policy.as_policy()
    if not (hasattr(policy, "reset") and hasattr(policy, "act")):
        raise TypeError(f"{type(policy).__name__} is not a policy: it needs reset() and act(obs), "
                        f"or as_policy(), or pass the folder of a saved policy")
    return policy


def rollout(policy: Any, env, seed: int, video: str | Path | None = None,
            max_steps: int | None = None) -> EpisodeResult:
    """One episode of ``policy`` in ``env`` from ``reset(seed=seed)``; the policy is reset first
    (with the episode seed, where its ``reset`` takes one: it keys a CAMP policy's noise)."""
    if "seed" in inspect.signature(policy.reset).parameters:
        policy.reset(seed=seed)
    else:
        policy.reset()
    obs, info = env.reset(seed=seed)
    progress = _Progress(env)
    progress.update()
    frames = [env.render()] if video else []
    success_once, failure, steps = False, None, 0
    limit = max_steps or (env.spec.max_episode_steps if env.spec is not None else None) or 10_000
    success = False
    while steps < limit:
        action = policy.act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        success = bool(info.get("is_success", False))
        success_once = success_once or success
        failure = failure or info.get("failure")
        progress.update()
        if video:
            frames.append(annotate(env.render(), True if success_once else None))
        if terminated or truncated:
            break
    if video:
        frames[-1] = annotate(frames[-1], success_once)
        write_video(video, frames)
    return EpisodeResult(seed=seed, success=success_once, steps=steps, failure=failure,
                         success_once=success_once, success_at_end=success,
                         video=str(video) if video else None, progress=progress.result())


def _run_seeds(policy, env_id, obs_mode, env_kwargs, jobs, video_dir, bar) -> list[EpisodeResult]:
    """The episodes of ``jobs`` (``(seed, want_video)``) one after the other in one env."""
    env = _make_eval_env(env_id, obs_mode, env_kwargs, video_dir)
    out = []
    for job in jobs:
        out.append(_run_job(policy, env, env_id, video_dir, job))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(success=f"{sum(r.success for r in out)}/{len(out)}")
    env.close()
    return out


def _make_eval_env(env_id: str, obs_mode: str, env_kwargs: dict, video_dir: Any):
    return envs.make_env(env_id, obs_mode=obs_mode,
                         render_mode="rgb_array" if video_dir else None, **env_kwargs)


def _run_job(policy, env, env_id: str, video_dir: Any, job: tuple[int, bool]) -> EpisodeResult:
    seed, want_video = job
    video = Path(video_dir) / f"{env_id.replace('/', '_')}_seed{seed}.mp4" if want_video else None
    return rollout(policy, env, seed, video=video)


# --- parallel evaluation: one env and one copy of the policy per process ----------------------
_PROCESS: dict[str, Any] = {}


def _process_init(policy: Any, env_id: str, obs_mode: str, env_kwargs: dict, video_dir: Any,
                  threads: int) -> None:
    """Load the policy and make the env of one process. An error is kept for the first job to
    raise in the parent: a ``Pool`` whose initializer fails starts new processes forever, so
    a policy folder that does not load would hang the evaluation instead of naming why."""
    import torch

    try:
        torch.set_num_threads(threads)
        _PROCESS.update(policy=_as_rollout_policy(policy), env_id=env_id, video_dir=video_dir,
                        env=_make_eval_env(env_id, obs_mode, env_kwargs, video_dir))
    except Exception as e:
        _PROCESS["error"] = e


def _process_job(job: tuple[int, bool]) -> EpisodeResult:
    p = _PROCESS
    if "error" in p:
        raise p["error"]
    return _run_job(p["policy"], p["env"], p["env_id"], p["video_dir"], job)


def _run_parallel(policy: Any, env_id: str, obs_mode: str, env_kwargs: dict, jobs: list,
                  video_dir: Any, num_envs: int, threads: int, bar: Any) -> list[EpisodeResult]:
    """The episodes of ``jobs`` on ``num_envs`` processes, each holding one env and its own
    copy of the policy; an idle process takes the next seed (so a slow episode holds up no
    other)."""
    import pickle

    if not isinstance(policy, (str, Path)):
        try:  # the fitted estimator itself travels (it pickles without its inference caches)
            pickle.dumps(policy)
        except Exception as e:
            raise ValueError(f"num_envs > 1 sends the policy to {num_envs} processes, and this "
                             f"{type(policy).__name__} cannot be pickled ({e}): save it and pass "
                             f"its folder") from e
    else:
        policy = str(policy)
    ctx = mp.get_context("spawn")
    out = []
    with ctx.Pool(num_envs, initializer=_process_init,
                  initargs=(policy, env_id, obs_mode, env_kwargs, video_dir, threads)) as pool:
        for r in pool.imap_unordered(_process_job, jobs):
            out.append(r)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(success=f"{sum(x.success for x in out)}/{len(out)}")
    return sorted(out, key=lambda r: r.seed)


def recorded_task(policy: Any) -> dict | None:
    """What a policy's checkpoint records of the demonstrations it learned from:
    ``{"env_id": ..., "env_kwargs": {...}}``, or None for a policy that records nothing."""
    spec = None
    if isinstance(policy, (str, Path)):
        from camp.base import saved_folder

        try:
            spec = json.loads((saved_folder(policy) / "config.json").read_text())["spec"]
        except (OSError, ValueError, KeyError):
            return None
    else:
        est = getattr(policy, "estimator", policy)
        spec = getattr(est, "spec_", None)
    if not isinstance(spec, dict):
        return None
    return {"env_id": spec.get("env_id"), "env_kwargs": dict(spec.get("env_kwargs") or {})}


def check_task(policy: Any, env_id: str, allow_other_task: bool = False) -> dict | None:
    """Refuse a policy trained on another task than ``env_id`` (its checkpoint records the
    task); returns what it records. A Memory-Manip task and its PyBullet twin count as one."""
    rec = recorded_task(policy)
    trained = rec["env_id"] if rec else None
    if trained and not allow_other_task and not envs.same_task(trained, env_id):
        raise ValueError(f"this policy was trained on {trained} (its checkpoint records the "
                         f"task), not {env_id}: evaluate it on {trained}, or pass "
                         f"--allow-other-task (allow_other_task=True) to run it anyway")
    return rec


def evaluate_policy(policy: Any, env_id: str, episodes: int = 50, seed: int = 0,
                    obs_mode: str = "state", env_kwargs: dict | None = None,
                    video_dir: str | Path | None = None, n_videos: int = 3, workers: int = 1,
                    exclude_seeds: Iterable[int] | None = None, progress: bool = True,
                    out: str | Path | None = None,
                    max_episode_steps: int | None = None, num_envs: int = 1,
                    allow_other_task: bool = False,
                    threads_per_env: int | None = None) -> EvalResult:
    """Roll ``policy`` out on ``episodes`` evaluation seeds of ``env_id`` and score it.

    Parameters
    ----------
    policy
        A rollout policy (``reset``/``act``), an estimator with ``as_policy()``, or the folder of
        a saved one. A policy whose checkpoint records its task is refused on another task
        (``allow_other_task``); for a stock ManiSkill task the env takes the control mode,
        cameras and robot of its demonstrations where ``env_kwargs`` does not set them.
    seed
        Evaluation seeds are ``EVAL_SEED_OFFSET + seed + i``.
    exclude_seeds
        Demonstration seeds; an overlap with the evaluation seeds is an error.
    video_dir, n_videos
        Write mp4s of the first ``n_videos`` episodes (a green border once solved, red at a
        failed end).
    num_envs
        Environments run in parallel, each in its own process with its own copy of the policy
        (a saved folder is loaded there, an estimator is pickled). Every episode keeps its seed
        and runs exactly as in the serial evaluation (batch-1 inference, the policy reset with
        the episode seed), so the results are the same, episode for episode, for a
        deterministic policy with the same number of torch threads (``threads_per_env``;
        batching the envs into one policy call would not be: CPU kernels sum in another order
        at another batch size, and rollouts amplify the last-bit differences).
    workers
        The former name of ``num_envs`` (used when ``num_envs`` is 1).
    threads_per_env
        Torch threads in each process (default ``cpu_count // num_envs``, at least 1).
    allow_other_task
        Evaluate a policy whose checkpoint records another task.
    max_episode_steps
        Another episode limit than the task's registered one (an analysis: how many time-outs
        were slow successes, and how many turn into memory failures given more time).
    """
    env_kwargs = dict(env_kwargs or {})
    rec = check_task(policy, env_id, allow_other_task)
    if rec and envs.is_stock_maniskill(env_id) and envs.same_task(rec["env_id"], env_id):
        from camp.maniskill.stock import task_kwargs

        # the demos' control mode (what the actions mean), cameras and robot
        env_kwargs = {**task_kwargs(rec["env_kwargs"]), **env_kwargs}
    num_envs = int(num_envs) if int(num_envs) > 1 else int(workers)
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if max_episode_steps is not None:
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        env_kwargs["max_episode_steps"] = int(max_episode_steps)
    seeds = [EVAL_SEED_OFFSET + seed + i for i in range(episodes)]
    if exclude_seeds is not None:
        overlap = sorted(set(seeds) & set(int(s) for s in exclude_seeds))
        if overlap:
            raise ValueError(f"evaluation seeds {overlap[:5]} are demonstration seeds; choose another --seed")
    jobs = [(s, bool(video_dir) and i < n_videos) for i, s in enumerate(seeds)]
    t0 = time.time()
    bar = progress_bar(total=episodes, desc=f"eval {env_id}", unit="ep", disable=not progress)
    if num_envs > 1:
        threads = threads_per_env or max(1, (os.cpu_count() or 1) // num_envs)
        results = _run_parallel(policy, env_id, obs_mode, env_kwargs, jobs, video_dir,
                                num_envs, threads, bar)
    else:
        import torch

        threads = torch.get_num_threads()
        results = _run_seeds(_as_rollout_policy(policy), env_id, obs_mode, env_kwargs, jobs,
                             video_dir, bar)
    bar.close()
    n_success = sum(r.success for r in results)
    config = {"env_id": env_id, "episodes": episodes, "seed": seed, "obs_mode": obs_mode,
              "env_kwargs": env_kwargs, "eval_seeds": [seeds[0], seeds[-1]] if seeds else [],
              "policy": str(policy) if isinstance(policy, (str, Path)) else type(policy).__name__,
              "num_envs": num_envs, "threads_per_env": threads,
              "wall_s": round(time.time() - t0, 1),
              "versions": versions()}
    result = EvalResult(env_id=env_id, success_rate=n_success / max(len(results), 1),
                        ci95=wilson_interval(n_success, len(results)),
                        mean_steps=float(np.mean([r.steps for r in results])) if results else 0.0,
                        episodes=results, config=config)
    if out is not None:
        result.save(out)
    return result
