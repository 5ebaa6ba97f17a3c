"""Evaluating a policy by rollouts: success rate with a confidence interval, per-episode records.

Evaluation seeds are disjoint from demonstration seeds by construction: demonstrations are
collected from small seeds (``seed, seed + 1, ...``), evaluation starts at
:data:`EVAL_SEED_OFFSET` ``+ seed``; pass ``exclude_seeds`` (the demo seeds) to have it checked.
A policy is anything with ``reset()`` and ``act(obs) -> action``, or an estimator with
``as_policy()``, or the path of a saved estimator (needed for rollouts in several processes).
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
from tqdm.auto import tqdm

from camp import envs
from camp.data import versions
from camp.evaluation.video import annotate, write_video

EVAL_SEED_OFFSET = 1_000_000


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a success rate (sound at 0% and 100%, unlike the normal one)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass
class EpisodeResult:
    seed: int
    success: bool
    steps: int
    failure: str | None = None
    success_once: bool = False
    success_at_end: bool = False
    video: str | None = None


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
        if video:
            frames.append(annotate(env.render(), True if success_once else None))
        if terminated or truncated:
            break
    if video:
        frames[-1] = annotate(frames[-1], success_once)
        write_video(video, frames)
    return EpisodeResult(seed=seed, success=success_once, steps=steps, failure=failure,
                         success_once=success_once, success_at_end=success,
                         video=str(video) if video else None)


def _worker(args: tuple) -> list[EpisodeResult]:
    policy_path, env_id, obs_mode, env_kwargs, seeds, video_dir, n_videos, threads = args
    import torch

    torch.set_num_threads(threads)
    policy = _as_rollout_policy(policy_path)
    return _run_seeds(policy, env_id, obs_mode, env_kwargs, seeds, video_dir, n_videos, None)


def _run_seeds(policy, env_id, obs_mode, env_kwargs, seeds, video_dir, n_videos, bar) -> list[EpisodeResult]:
    env = envs.make_env(env_id, obs_mode=obs_mode, render_mode="rgb_array" if video_dir else None,
                        **env_kwargs)
    out = []
    for seed, want_video in seeds:
        video = Path(video_dir) / f"{env_id.replace('/', '_')}_seed{seed}.mp4" if want_video else None
        out.append(rollout(policy, env, seed, video=video))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(success=f"{sum(r.success for r in out)}/{len(out)}")
    env.close()
    return out


def evaluate_policy(policy: Any, env_id: str, episodes: int = 50, seed: int = 0,
                    obs_mode: str = "state", env_kwargs: dict | None = None,
                    video_dir: str | Path | None = None, n_videos: int = 3, workers: int = 1,
                    exclude_seeds: Iterable[int] | None = None, progress: bool = True,
                    out: str | Path | None = None,
                    max_episode_steps: int | None = None) -> EvalResult:
    """Roll ``policy`` out on ``episodes`` evaluation seeds of ``env_id`` and score it.

    Parameters
    ----------
    policy
        A rollout policy (``reset``/``act``), an estimator with ``as_policy()``, or the folder of
        a saved one (required for ``workers > 1``: each process loads its own copy).
    seed
        Evaluation seeds are ``EVAL_SEED_OFFSET + seed + i``.
    exclude_seeds
        Demonstration seeds; an overlap with the evaluation seeds is an error.
    video_dir, n_videos
        Write mp4s of the first ``n_videos`` episodes (a green border once solved, red at a
        failed end).
    workers
        Processes for rollouts; each gets ``cpu_count // workers`` torch threads.
    max_episode_steps
        Another episode limit than the task's registered one (an analysis: how many time-outs
        were slow successes, and how many turn into memory failures given more time).
    """
    env_kwargs = dict(env_kwargs or {})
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
    if workers > 1:
        if not isinstance(policy, (str, Path)):
            raise ValueError("workers > 1 needs the policy's saved folder (each process loads it)")
        threads = max(1, (os.cpu_count() or 1) // workers)
        chunks = [jobs[i::workers] for i in range(workers)]
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers) as pool:
            parts = pool.map(_worker, [(str(policy), env_id, obs_mode, env_kwargs, c, video_dir,
                                        n_videos, threads) for c in chunks])
        results = sorted((r for p in parts for r in p), key=lambda r: r.seed)
    else:
        rollout_policy = _as_rollout_policy(policy)
        bar = tqdm(total=episodes, desc=f"eval {env_id}", unit="ep", disable=not progress)
        results = _run_seeds(rollout_policy, env_id, obs_mode, env_kwargs, jobs, video_dir,
                             n_videos, bar)
        bar.close()
    n_success = sum(r.success for r in results)
    config = {"env_id": env_id, "episodes": episodes, "seed": seed, "obs_mode": obs_mode,
              "env_kwargs": env_kwargs, "eval_seeds": [seeds[0], seeds[-1]] if seeds else [],
              "policy": str(policy) if isinstance(policy, (str, Path)) else type(policy).__name__,
              "workers": workers, "wall_s": round(time.time() - t0, 1), "versions": versions()}
    result = EvalResult(env_id=env_id, success_rate=n_success / max(len(results), 1),
                        ci95=wilson_interval(n_success, len(results)),
                        mean_steps=float(np.mean([r.steps for r in results])) if results else 0.0,
                        episodes=results, config=config)
    if out is not None:
        result.save(out)
    return result
