"""The PyBullet Franka Panda twin of Memory-Manip-Bench.

The same tasks as :mod:`maniskill_tasks`, from the same simulator-free definitions
(:mod:`maniskill_tasks.definitions`), on PyBullet's Panda, with the same observation and action
interface. Importing the package registers the ids with Gymnasium:

=====================================  ===================================
id                                     twin of
=====================================  ===================================
MemoryManipBullet/UncoverBlocks-v0     MemoryManip/UncoverBlocks-v0
MemoryManipBullet/ButtonLightbulb-v0   MemoryManip/ButtonLightbulb-v0
MemoryManipBullet/ProbeInsert-v0       MemoryManip/ProbeInsert-v0
MemoryManipBullet/StackLego-v0         MemoryManip/StackLego-v0
=====================================  ===================================

Use :func:`make_env` (or ``camp.envs.make_env`` with the id) and :func:`make_expert`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from maniskill_tasks.experts import WaypointExpert
from pybullet_franka.base import BulletTaskEnv
from pybullet_franka.button_lightbulb import ButtonLightbulbBullet
from pybullet_franka.probe_insert import ProbeInsertBullet
from pybullet_franka.stack_lego import StackLegoBullet
from pybullet_franka.uncover_blocks import UncoverBlocksBullet

TASKS: dict[str, type[BulletTaskEnv]] = {
    cls.TASK_ID: cls for cls in (UncoverBlocksBullet, ButtonLightbulbBullet, ProbeInsertBullet, StackLegoBullet)
}
TASK_IDS: tuple[str, ...] = tuple(TASKS)

for _id, _cls in TASKS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=f"{_cls.__module__}:{_cls.__name__}", max_episode_steps=_cls.MAX_EPISODE_STEPS)


def make_env(task_id: str, obs_mode: str = "state", render_mode: str | None = None, **kw: Any) -> BulletTaskEnv:
    """Make a task of the twin as a numpy Gymnasium env.

    Parameters
    ----------
    task_id : one of :data:`TASK_IDS`.
    obs_mode : ``"state"`` (visible state + proprioception) or ``"rgb"`` (two cameras + proprioception).
    render_mode : ``None`` or ``"rgb_array"``.
    **kw : see :class:`~pybullet_franka.base.BulletTaskEnv` (``ignore_terminations``,
        ``camera_size``, ``max_episode_steps``, ``robot_init_qpos_noise``).
    """
    if task_id not in TASKS:
        raise KeyError(f"unknown task of the PyBullet twin {task_id!r}; known: {', '.join(TASK_IDS)}")
    return TASKS[task_id](obs_mode=obs_mode, render_mode=render_mode, **kw)


def make_expert(env: Any, seed: int | None = None) -> WaypointExpert:
    """The scripted expert for ``env`` (the task definition's waypoints, as in ManiSkill)."""
    return WaypointExpert(env, seed=seed)


__all__ = ["TASK_IDS", "TASKS", "make_env", "make_expert", "BulletTaskEnv"]
