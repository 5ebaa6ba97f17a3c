"""A tiny synthetic POMDP whose right action depends on an event the observation no longer shows.

The cheapest proof that a memory works (used by the tests and the speed benchmark).

Cue task, episodes of ``length`` steps:

* Observation ``state = [cue_t, phase_t]``: ``cue_0 = c`` (``c`` = -1 or +1, drawn per
  episode), ``cue_t = 0`` for ``t >= 1``; ``phase_t = t / (length - 1)``. Observations do not
  depend on actions, so a rollout is the fixed observation sequence of its cue.
* Expert action ``[x_t, 0]``: ``x_t = 0.5 c`` for the first ``cue_steps`` steps (the robot
  "points" at the cue), ``0`` in the middle, ``c`` for the last ``answer_steps`` steps
  (the answer). The second action dim never varies. Small Gaussian noise on ``x``.
* Aliasing: at every step after the first, the observations of the ``c = -1`` and ``c = +1``
  episodes are identical, but the answer differs. A policy that sees ``n`` recent observations
  is at chance once ``t >= n`` unless it remembers; a memory that reconstructs its own past
  actions holds ``c`` (the first actions encode it).
"""

from __future__ import annotations

import numpy as np

from camp.data import Dataset, Episode


def cue_episode(cue: int, length: int = 16, cue_steps: int = 2, answer_steps: int = 4,
                noise: float = 0.02, rng: np.random.Generator | None = None) -> Episode:
    """One demonstration of the cue task (``length + 1`` observations, ``length`` actions)."""
    if cue not in (-1, 1):
        raise ValueError(f"cue must be -1 or +1, got {cue}")
    rng = rng if rng is not None else np.random.default_rng(0)
    obs = cue_observations(cue, length)
    x = np.zeros(length, np.float32)
    x[:cue_steps] = 0.5 * cue
    x[length - answer_steps:] = cue
    x += rng.normal(0.0, noise, length).astype(np.float32)
    actions = np.stack([x, np.zeros(length, np.float32)], axis=1)
    return Episode(obs={"state": obs}, actions=actions, success=True, info={"cue": int(cue)})


def cue_observations(cue: int, length: int = 16) -> np.ndarray:
    """The ``(length + 1, 2)`` observation sequence of an episode with cue ``cue``."""
    t = np.arange(length + 1)
    obs = np.zeros((length + 1, 2), np.float32)
    obs[0, 0] = cue
    obs[:, 1] = np.minimum(t, length - 1) / max(length - 1, 1)
    return obs


def cue_dataset(n_episodes: int = 40, length: int = 16, seed: int = 0, **kw) -> Dataset:
    """Balanced demonstrations: half the episodes with each cue."""
    rng = np.random.default_rng(seed)
    cues = np.array([1, -1] * ((n_episodes + 1) // 2))[:n_episodes]
    eps = [cue_episode(int(c), length, rng=rng, **kw) for c in cues]
    return Dataset(eps, env_id="Synthetic/Cue-v0", env_kwargs={"length": length})


def cue_success_rate(policy, n_episodes: int = 20, length: int = 16, answer_steps: int = 4
                     ) -> float:
    """Roll ``policy`` (``reset``/``act``) on balanced cues; an episode succeeds when the mean
    ``x`` of its last ``answer_steps`` actions has the sign of the cue."""
    wins = 0
    for i in range(n_episodes):
        cue = 1 if i % 2 == 0 else -1
        obs = cue_observations(cue, length)
        policy.reset()
        xs = [float(np.asarray(policy.act({"state": obs[t]}))[0]) for t in range(length)]
        wins += int(np.sign(np.mean(xs[-answer_steps:])) == cue)
    return wins / n_episodes


def cue_image_episode(cue: int, length: int = 12, size: int = 96, wrist: bool = False,
                      rng: np.random.Generator | None = None) -> Episode:
    """The cue task seen through cameras: the cue is a bright square on the left (``-1``) or
    right (``+1``) of the third-person image at ``t = 0`` only; later frames are blank.

    Parts: ``pixels`` + ``agent_pos`` (``[phase, 0]``), or with ``wrist=True`` the Franka layout
    ``third_rgb`` + ``wrist_rgb`` + ``proprio`` (the wrist view shows the cue *at every step*, so
    a memory that wrongly looked at the wrist camera would be told the cue, see the tests).
    """
    ep = cue_episode(cue, length, rng=rng)
    state = ep.obs["state"]
    frames = np.zeros((length + 1, size, size, 3), np.uint8)
    half = size // 2
    cols = slice(2, half - 2) if cue < 0 else slice(half + 2, size - 2)
    frames[0, half - 6: half + 6, cols] = 255
    pos = np.stack([state[:, 1], np.zeros(length + 1, np.float32)], axis=1)
    if wrist:
        wrist_frames = np.repeat(frames[:1], length + 1, axis=0)
        proprio = np.concatenate([pos, np.zeros((length + 1, 5), np.float32)], axis=1)
        obs = {"third_rgb": frames, "wrist_rgb": wrist_frames, "proprio": proprio}
    else:
        obs = {"pixels": frames, "agent_pos": pos}
    return Episode(obs=obs, actions=ep.actions, success=True, info={"cue": int(cue)})


def cue_image_dataset(n_episodes: int = 8, length: int = 12, size: int = 96, wrist: bool = False,
                      seed: int = 0) -> Dataset:
    """Balanced image demonstrations of the cue task (see :func:`cue_image_episode`)."""
    rng = np.random.default_rng(seed)
    cues = np.array([1, -1] * ((n_episodes + 1) // 2))[:n_episodes]
    eps = [cue_image_episode(int(c), length, size, wrist, rng) for c in cues]
    return Dataset(eps, env_id="Synthetic/CueImage-v0", env_kwargs={"length": length})
