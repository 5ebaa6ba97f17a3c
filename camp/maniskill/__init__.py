"""CAMP and ManiSkill 3: stock ManiSkill tasks in the project's pipeline, and CAMP policies in
ManiSkill's own evaluation loops.

* :mod:`camp.maniskill.stock`: any registered ManiSkill 3 task (``PickCube-v1``, ...) as the
  project's numpy env (:class:`~camp.maniskill.stock.StockManiSkillEnv`), with ManiSkill's
  motion-planning solutions as the demonstrator where they exist
  (:class:`~camp.maniskill.stock.MotionPlanningExpert`). ``camp.envs`` dispatches to it.
* :mod:`camp.maniskill.agent`: :class:`~camp.maniskill.agent.ManiSkillAgent`, the drop-in policy
  for a ManiSkill user's own loop (batched torch observations in, batched torch actions out, one
  memory per parallel env), and :func:`~camp.maniskill.agent.make_cpu_vector_env`.
* The rule that turns ManiSkill's nested observations into named parts is
  :mod:`camp.data.maniskill_obs` (shared with the dataset loader).

Nothing here imports SAPIEN until it is used.
"""

from __future__ import annotations

_LAZY = {"ManiSkillAgent": "camp.maniskill.agent", "make_cpu_vector_env": "camp.maniskill.agent",
         "StockManiSkillEnv": "camp.maniskill.stock",
         "MotionPlanningExpert": "camp.maniskill.stock"}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    import importlib

    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'camp.maniskill' has no attribute {name!r}")
