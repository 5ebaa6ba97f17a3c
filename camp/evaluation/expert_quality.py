"""How good a demonstrator is an expert? The measures of ``benchmarks/expert_quality.py``.

A policy can only be as good as the demonstrations it imitates, so an expert is judged on what
makes demonstrations learnable, not only on its success rate:

- **success under execution noise**: the expert's targets are executed with slowly varying
  (AR(1), correlation 0.9) offsets of a given size, as a learned policy's imprecision would be;
  the expert still sees the real state and replans, so a good one corrects the error;
- **chunk disagreement**: at near-identical states of two different episodes, how far apart are
  the next 8 actions (the closest quarter of cross-episode nearest neighbours, median px)? A
  demonstrator whose actions are a function of what it sees scores low;
- **length** (mean and 95th percentile of successful episodes) against the step limit, which
  leaves a policy slack for its mistakes;
- **near-wall share**: how often the demonstrations show a T within 40 px of the boundary,
  where learned policies get stuck.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from camp.evaluation.demos import ActionNoise
from pusht_tasks.core import tee_polygons

NEAR_WALL_PX = 40.0   # a T corner this close to the boundary counts as "near a wall"
CHUNK = 8             # actions compared per chunk (the policies' execution horizon)


@dataclass
class ExpertEpisode:
    """One expert episode: outcome, observations (keypoints), the expert's own targets."""

    success: bool
    failure: str | None
    length: int
    obs: np.ndarray = field(repr=False)
    actions: np.ndarray = field(repr=False)
    near_wall: np.ndarray = field(repr=False)


def block_near_wall(env, margin: float = NEAR_WALL_PX) -> bool:
    """Whether any T corner of ``env`` is within ``margin`` px of the workspace boundary."""
    u = env.unwrapped
    for i in range(u.n_blocks):
        for part in tee_polygons(*u.sim.block_pose(i)):
            for x, y in part:
                if min(x - 5.0, 506.0 - x, y - 5.0, 506.0 - y) < margin:
                    return True
    return False


def run_expert(task_id: str, seed: int, noise_px: float = 0.0,
               reset_options: dict | None = None) -> ExpertEpisode:
    """Roll out ``task_id``'s expert from ``reset(seed=seed)``, its targets executed with AR(1)
    noise of ``noise_px`` px stationary std (the DART noise of demonstration collection)."""
    import pusht_tasks

    env = pusht_tasks.make_env(task_id, obs_mode="keypoints")
    expert = pusht_tasks.make_expert(env)
    obs, info = env.reset(seed=seed, options=reset_options)
    expert.reset(seed=seed)
    span = float(env.action_space.high[0] - env.action_space.low[0])
    noise = ActionNoise(env.action_space, noise_px / span, seed) if noise_px > 0 else None
    observations, actions, wall = [], [], []
    while True:
        label = np.asarray(expert.act(obs, info), dtype=np.float32)
        observations.append(np.asarray(obs, dtype=np.float64))
        actions.append(label)
        wall.append(block_near_wall(env))
        obs, _, term, trunc, info = env.step(label if noise is None else noise(label))
        if term or trunc:
            break
    return ExpertEpisode(bool(info["is_success"]), info.get("failure"), len(actions),
                         np.stack(observations), np.stack(actions), np.array(wall))


def chunk_disagreement(obs: list[np.ndarray], actions: list[np.ndarray], samples: int = 1500,
                       seed: int = 0, horizon: int = CHUNK) -> dict[str, float]:
    """Median distance of the next ``horizon`` actions at near-identical states of different
    episodes (over the closest quarter of cross-episode nearest neighbours).

    Parameters
    ----------
    obs, actions : list of numpy.ndarray
        Per episode, ``(T, obs_dim)`` observations and the ``(T, 2)`` actions taken there.
    """
    chunks, ep_ids = [], []
    for i, a in enumerate(actions):
        n = len(a)
        idx = np.minimum(np.arange(n)[:, None] + np.arange(horizon)[None], n - 1)
        chunks.append(a[idx])
        ep_ids.append(np.full(n, i))
    O = np.concatenate(obs)
    C, E = np.concatenate(chunks), np.concatenate(ep_ids)
    pick = np.random.default_rng(seed).choice(len(O), min(samples, len(O)), replace=False)
    dist, chunk = [], []
    for i in pick:
        d = np.linalg.norm(O - O[i], axis=1)
        d[E == E[i]] = np.inf
        j = int(np.argmin(d))
        dist.append(d[j])
        chunk.append(np.linalg.norm(C[j] - C[i], axis=1).mean())
    dist, chunk = np.array(dist), np.array(chunk)
    close = dist <= np.percentile(dist, 25)
    return {"obs_distance": float(np.median(dist[close])),
            "chunk_disagreement": float(np.median(chunk[close])),
            "chunks_over_40px": float((chunk[close] > 40).mean())}


def smoothness(actions: list[np.ndarray], obs: list[np.ndarray]) -> dict[str, float]:
    """How the targets move: median per-step jump, share of jumps over 30 px, median lead of the
    target over the pusher (the observation's first two entries)."""
    jumps = np.concatenate([np.linalg.norm(np.diff(a, axis=0), axis=1) for a in actions])
    lead = np.concatenate([np.linalg.norm(a - o[:, :2], axis=1) for a, o in zip(actions, obs)])
    return {"median_jump": float(np.median(jumps)), "jumps_over_30px": float((jumps > 30).mean()),
            "median_lead": float(np.median(lead)), "p90_lead": float(np.percentile(lead, 90))}
