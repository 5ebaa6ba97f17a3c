"""Memory-T-Bench: Push-T and four memory variants on pymunk, with scripted experts.

Importing the package registers the Gymnasium ids in :data:`TASK_IDS`::

    import gymnasium as gym
    import pusht_tasks
    env = pusht_tasks.make_env("MemoryT/MultiGoals-v0", obs_mode="pixels_agent_pos")
    expert = pusht_tasks.make_expert(env)
    obs, info = env.reset(seed=0)
    expert.reset()
    obs, reward, terminated, truncated, info = env.step(expert.act(obs, info))

``gym.make(task_id, obs_type=...)`` works as well. All tasks share the reference Push-T dynamics
(:mod:`pusht_tasks.core`) and differ only in layout and in what is hidden.
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

#: Registered ids with their entry points and episode limits (steps of 0.1 s).
#: The memory tasks' limits were set at about 1.3x the longest successful episode of the first
#: experts on seeds 0..99, to keep episodes (and CPU training cost) short; the current experts'
#: longest are 189 (Multi-Goals), 177 and 197 (Swap) on those seeds (README). Find-Track-v1 has
#: 600 steps so that its expert's 95th-percentile episode (367) is within two thirds of it.
_SPECS = {
    "MemoryT/PushT-v0": ("pusht_tasks.push_t:PushTEnv", 300),
    "MemoryT/MultiGoals-v0": ("pusht_tasks.multi_goals:MultiGoalsEnv", 250),
    "MemoryT/SwapDirect-v0": ("pusht_tasks.swap_direct:SwapDirectEnv", 300),
    "MemoryT/SwapShuffle-v0": ("pusht_tasks.swap_shuffle:SwapShuffleEnv", 300),
    "MemoryT/FindTrack-v1": ("pusht_tasks.find_track:FindTrackEnv", 600),
}
#: The current version of each task: what the bench, the tests and the docs use.
TASK_IDS: tuple[str, ...] = tuple(_SPECS)
#: Earlier versions, still registered so that the results and checkpoints made with them can be
#: evaluated again; ``camp.envs`` accepts them, ``camp-cli tasks`` lists only :data:`TASK_IDS`.
SUPERSEDED_IDS: tuple[str, ...] = ("MemoryT/FindTrack-v0",)
_SPECS["MemoryT/FindTrack-v0"] = ("pusht_tasks.find_track:FindTrackEnv", 450)

for _tid, (_entry, _steps) in _SPECS.items():
    if _tid not in registry:
        register(id=_tid, entry_point=_entry, max_episode_steps=_steps)


def make_env(task_id: str, obs_mode: str = "state", render_mode: str | None = None, **kw) -> gym.Env:
    """Make a Memory-T-Bench env (``gym.make(task_id, obs_type=obs_mode, ...)``).

    Parameters
    ----------
    task_id : str
        One of :data:`TASK_IDS`.
    obs_mode : str
        ``"state"``, ``"keypoints"``, ``"pixels"`` or ``"pixels_agent_pos"``.
    render_mode : str or None
        ``"rgb_array"`` for :meth:`render` frames.
    **kw
        Passed to the env (``observation_size``, ``render_size``) or to ``gym.make``
        (``max_episode_steps``).

    Returns
    -------
    gymnasium.Env
        The env wrapped in Gymnasium's standard wrappers (TimeLimit, OrderEnforcing, ...).
    """
    if task_id not in _SPECS:
        raise ValueError(f"unknown task id {task_id!r}; Memory-T-Bench has {list(TASK_IDS)}")
    return gym.make(task_id, obs_type=obs_mode, render_mode=render_mode, **kw)


def make_expert(env: gym.Env):
    """The scripted expert of ``env``'s task (reads the privileged state of ``env.unwrapped``).

    Returns
    -------
    object
        An expert with ``reset()`` and ``act(obs, info) -> action``.
    """
    from pusht_tasks.experts import make_expert as _make

    return _make(env)


__all__ = ["TASK_IDS", "SUPERSEDED_IDS", "make_env", "make_expert"]
