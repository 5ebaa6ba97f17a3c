"""One entry point to every task of the project, whatever simulator it runs on.

Task ids carry their benchmark in the namespace: ``MemoryT/...`` tasks live in
:mod:`pusht_tasks` (pymunk), ``MemoryManip/...`` tasks in :mod:`maniskill_tasks` (ManiSkill 3),
and their PyBullet twins ``MemoryManipBullet/...`` in :mod:`pybullet_franka`.
The task packages are imported lazily, so that using Memory-T-Bench never pays for importing
SAPIEN.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym

_BACKENDS = {"MemoryT": "pusht_tasks", "MemoryManip": "maniskill_tasks", "MemoryManipBullet": "pybullet_franka"}


def task_package(task_id: str):
    """The task package that defines ``task_id``."""
    namespace = task_id.split("/", 1)[0] if "/" in task_id else None
    if namespace not in _BACKENDS:
        raise ValueError(f"unknown task id {task_id!r}: ids look like 'MemoryT/MultiGoals-v0', "
                         f"'MemoryManip/FindSoda-v0' or 'MemoryManipBullet/StackLego-v0' (see `camp-cli tasks`)")
    pkg = importlib.import_module(_BACKENDS[namespace])
    if task_id not in pkg.TASK_IDS:
        raise ValueError(f"unknown task id {task_id!r}; {pkg.__name__} defines {list(pkg.TASK_IDS)}")
    return pkg


def make_env(task_id: str, obs_mode: str = "state", render_mode: str | None = None,
             **kwargs: Any) -> gym.Env:
    """Make the numpy Gymnasium env of a task (see docs/architecture.md for its contract)."""
    return task_package(task_id).make_env(task_id, obs_mode=obs_mode, render_mode=render_mode,
                                          **kwargs)


def make_expert(env: gym.Env, task_id: str | None = None):
    """The scripted expert for an env made by :func:`make_env`."""
    if task_id is None:
        if env.spec is None:
            raise ValueError("this env has no spec: pass task_id to make_expert")
        task_id = env.spec.id
    return task_package(task_id).make_expert(env)


def all_task_ids() -> list[str]:
    """Every task id of every benchmark whose package imports here."""
    ids: list[str] = []
    for pkg_name in _BACKENDS.values():
        try:
            ids += list(importlib.import_module(pkg_name).TASK_IDS)
        except ImportError:
            continue
    return ids
