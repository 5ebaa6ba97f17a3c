"""Memory-Manip-Bench: memory-dependent manipulation tasks for ManiSkill 3 (Franka Panda).

Importing the package registers the tasks with ManiSkill and Gymnasium (``@register_env``):

==============================  ==============================  ==========================
id                              memory for                      hidden variable
==============================  ==============================  ==========================
MemoryManip/FindSoda-v1         learning from failure           drawer holding the soda
MemoryManip/OpenDoor-v1         learning from failure (short)   the unlocked door
MemoryManip/BlockSwap-v1        task progress                   initial block assignment
MemoryManip/UncoverBlocks-v1    learning from failure           cover hiding the block
MemoryManip/ButtonLightbulb-v1  learning from failure           button-to-bulb wiring
MemoryManip/ProbeInsert-v1      learning from failure           the deep hole
MemoryManip/StackLego-v1        learning from failure           the block that stacks
==============================  ==============================  ==========================

Use :func:`make_env` for the numpy/Gymnasium view (what ``check_env``, the experts, the CLI and
the policies see) and :func:`make_expert` for the scripted expert. The simulator-free task
definitions live in :mod:`memory_manip`.
"""

from __future__ import annotations

from typing import Any

from maniskill_tasks import (  # noqa: F401  (register the tasks)
    block_swap, button_lightbulb, find_soda, open_door, probe_insert, stack_lego, uncover_blocks,
)
from maniskill_tasks.adapter import ManiSkillAdapter
from memory_manip.experts import WaypointExpert

TASK_IDS: tuple[str, ...] = (
    "MemoryManip/FindSoda-v1",
    "MemoryManip/OpenDoor-v1",
    "MemoryManip/BlockSwap-v1",
    "MemoryManip/UncoverBlocks-v1",
    "MemoryManip/ButtonLightbulb-v1",
    "MemoryManip/ProbeInsert-v1",
    "MemoryManip/StackLego-v1",
)


def make_env(task_id: str, obs_mode: str = "state", render_mode: str | None = None, **kw: Any) -> ManiSkillAdapter:
    """Make a Memory-Manip-Bench task as a numpy Gymnasium env.

    Parameters
    ----------
    task_id : one of :data:`TASK_IDS`.
    obs_mode : ``"state"`` (visible state + proprioception) or ``"rgb"`` (two cameras + proprioception).
    render_mode : ``None`` or ``"rgb_array"``.
    **kw : see :class:`~maniskill_tasks.adapter.ManiSkillAdapter` (``ignore_terminations``,
        ``camera_size``, ``max_episode_steps``, task keyword arguments).
    """
    if task_id not in TASK_IDS:
        raise KeyError(f"unknown Memory-Manip-Bench task {task_id!r}; known: {', '.join(TASK_IDS)}")
    return ManiSkillAdapter(task_id, obs_mode=obs_mode, render_mode=render_mode, **kw)


def make_expert(env: Any, seed: int | None = None) -> WaypointExpert:
    """The scripted expert for ``env`` (an env from :func:`make_env`)."""
    return WaypointExpert(env, seed=seed)


__all__ = ["TASK_IDS", "make_env", "make_expert", "ManiSkillAdapter", "WaypointExpert"]
