"""The PyBullet Franka Panda twin of Memory-Manip-Bench.

The same tasks as :mod:`maniskill_tasks`, from the same simulator-free definitions
(:mod:`memory_manip`), on PyBullet's Panda, with the same observation and action
interface. Importing the package registers the ids with Gymnasium:

=====================================  ===================================
id                                     twin of
=====================================  ===================================
MemoryManipBullet/FindSoda-v1          MemoryManip/FindSoda-v1
MemoryManipBullet/OpenDoor-v1          MemoryManip/OpenDoor-v1
MemoryManipBullet/BlockSwap-v1         MemoryManip/BlockSwap-v1
MemoryManipBullet/UncoverBlocks-v1     MemoryManip/UncoverBlocks-v1
MemoryManipBullet/ButtonLightbulb-v1   MemoryManip/ButtonLightbulb-v1
MemoryManipBullet/ProbeInsert-v1       MemoryManip/ProbeInsert-v1
MemoryManipBullet/StackLego-v1         MemoryManip/StackLego-v1
=====================================  ===================================

The ids keep the ManiSkill tasks' versions: a twin implements the same version of the task's
definition.

Use :func:`make_env` (or ``camp.envs.make_env`` with the id) and :func:`make_expert`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from memory_manip.experts import WaypointExpert
from pybullet_franka.base import BulletTaskEnv
from pybullet_franka.block_swap import BlockSwapBullet
from pybullet_franka.button_lightbulb import ButtonLightbulbBullet
from pybullet_franka.find_soda import FindSodaBullet
from pybullet_franka.open_door import OpenDoorBullet
from pybullet_franka.probe_insert import ProbeInsertBullet
from pybullet_franka.stack_lego import StackLegoBullet
from pybullet_franka.uncover_blocks import UncoverBlocksBullet

TASKS: dict[str, type[BulletTaskEnv]] = {
    cls.TASK_ID: cls for cls in (FindSodaBullet, OpenDoorBullet, BlockSwapBullet, UncoverBlocksBullet,
                                 ButtonLightbulbBullet, ProbeInsertBullet, StackLegoBullet)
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
