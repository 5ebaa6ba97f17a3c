"""One entry point to every task the project runs, whatever simulator it is on.

Task ids carry their benchmark in the namespace: ``MemoryT/...`` tasks live in
:mod:`pusht_tasks` (pymunk), ``MemoryManip/...`` tasks in :mod:`maniskill_tasks` (ManiSkill 3),
and their PyBullet twins ``MemoryManipBullet/...`` in :mod:`pybullet_franka`. Besides those:

* any registered ManiSkill 3 task (``PickCube-v1``, ``PushCube-v1``, ...): the numpy env of
  :mod:`camp.maniskill.stock`, with ManiSkill's motion-planning solution as the expert where it
  has one;
* any other Gymnasium id whose spaces fit the contract below (:class:`GymTaskEnv`), for
  demonstrations brought from elsewhere (there is no expert to collect with).

The contract of a Gymnasium id: a ``Box`` observation (a vector: the part ``state``; or a
``uint8`` ``(H, W, C)`` image) or a ``Dict`` of such ``Box`` es (named parts), a ``Box`` action,
and success reported as ``info["is_success"]`` or ``info["success"]`` (missing: never
successful). Its only observation mode is ``state`` (whatever the env gives).

The task packages are imported lazily, so that using Memory-T-Bench never pays for importing
SAPIEN.
"""

from __future__ import annotations

import importlib
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np

_BACKENDS = {"MemoryT": "pusht_tasks", "MemoryManip": "maniskill_tasks", "MemoryManipBullet": "pybullet_franka"}


def _maniskill_registered(task_id: str) -> bool:
    try:
        from camp.maniskill.stock import is_registered
    except ImportError:  # ManiSkill not installed
        return False
    try:
        return is_registered(task_id)
    except ImportError:
        return False


class GymTaskEnv(gym.Wrapper):
    """A Gymnasium env checked against the contract of the module docstring, with
    ``info["is_success"]`` on every step."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        problems = _contract_problems(env.observation_space, env.action_space)
        if problems:
            raise ValueError(f"{env.spec.id if env.spec else env}: {'; '.join(problems)} (the "
                             f"Gymnasium contract of camp.envs: a Box observation or a Dict of "
                             f"Boxes, vectors or uint8 HxWxC images, and a Box action)")

    @staticmethod
    def _success(info: dict) -> dict:
        info = dict(info)
        info["is_success"] = bool(info.get("is_success", info.get("success", False)))
        return info

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        return obs, self._success(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._success(info)


def _contract_problems(obs_space: gym.Space, act_space: gym.Space) -> list[str]:
    problems = []
    parts = obs_space.spaces if isinstance(obs_space, gym.spaces.Dict) else {"state": obs_space}
    for name, space in parts.items():
        if not isinstance(space, gym.spaces.Box):
            problems.append(f"observation part {name!r} is a {type(space).__name__}, not a Box")
        elif not (len(space.shape) == 1 or (len(space.shape) == 3 and space.dtype == np.uint8)):
            problems.append(f"observation part {name!r} has shape {space.shape}: neither a "
                            f"vector nor a uint8 HxWxC image")
    if not isinstance(act_space, gym.spaces.Box):
        problems.append(f"the action space is a {type(act_space).__name__}, not a Box")
    return problems


def _make_gym_env(task_id: str, obs_mode: str = "state", render_mode: str | None = None,
                  **kwargs: Any) -> GymTaskEnv:
    if obs_mode != "state":
        raise ValueError(f"{task_id} is a plain Gymnasium env: its only observation mode is "
                         f"'state' (what the env gives), not {obs_mode!r}")
    return GymTaskEnv(gym.make(task_id, render_mode=render_mode, **kwargs))


def _no_expert(env: gym.Env) -> Any:
    raise ValueError(f"{env.spec.id if env.spec else env} has no scripted expert to collect "
                     f"demonstrations with: record them yourself (camp.data.DatasetWriter) and "
                     f"train on that file")


def task_package(task_id: str):
    """What defines ``task_id``: an object with ``make_env`` and ``make_expert``."""
    namespace = task_id.split("/", 1)[0] if "/" in task_id else None
    if namespace in _BACKENDS:
        pkg = importlib.import_module(_BACKENDS[namespace])
        if task_id not in pkg.TASK_IDS and task_id not in getattr(pkg, "SUPERSEDED_IDS", ()):
            raise ValueError(f"unknown task id {task_id!r}; {pkg.__name__} defines {list(pkg.TASK_IDS)}")
        return pkg
    if _maniskill_registered(task_id):
        return importlib.import_module("camp.maniskill.stock")
    if task_id in gym.registry:
        return SimpleNamespace(make_env=_make_gym_env, make_expert=_no_expert)
    raise ValueError(f"unknown task id {task_id!r}: ids look like 'MemoryT/MultiGoals-v0', "
                     f"'MemoryManip/FindSoda-v1', 'MemoryManipBullet/StackLego-v1' (see `camp-cli "
                     f"tasks`), a registered ManiSkill 3 id such as 'PickCube-v1' (`camp-cli tasks "
                     f"--maniskill`) or a registered Gymnasium id")


def is_project_task(task_id: str) -> bool:
    """Whether ``task_id`` is one of the project's own benchmarks (not a stock task)."""
    return "/" in task_id and task_id.split("/", 1)[0] in _BACKENDS


def is_stock_maniskill(task_id: str) -> bool:
    """Whether ``task_id`` is a stock ManiSkill 3 task (registered, not the project's)."""
    return not is_project_task(task_id) and _maniskill_registered(task_id)


def same_task(a: str | None, b: str | None) -> bool:
    """Whether two task ids name the same task: equal, or a Memory-Manip-Bench task and its
    PyBullet twin (one policy serves both simulators)."""
    if a is None or b is None:
        return True
    twin = {"MemoryManipBullet": "MemoryManip"}

    def canonical(t: str) -> str:
        ns, _, name = t.partition("/")
        return f"{twin.get(ns, ns)}/{name}" if name else t

    return canonical(a) == canonical(b)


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
