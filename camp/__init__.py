"""CAMP: Compressed Action Memory Policy.

The policy library of the project:

=====================  =====================================================================
``camp.base``          the estimator base every policy shares (params, predict/observe,
                       save/load), :func:`load`, :class:`RolloutPolicy`
``camp.policies``      one folder per policy (CAMP, the Diffusion Policy, ACT and PTP
                       baselines) and the registry of method names
``camp.nn``            network parts: U-Net, diffusion head, action memory, VQ, encoders
``camp.data``          the trajectory format, importers, normalization, training tensors
``camp.evaluation``    rollouts and success rates, demonstration collection, the bench, videos
``camp.envs``          every task by its id (the project's, stock ManiSkill 3 ids, Gymnasium
                       ids); ``camp.kinematics``: the Panda's FK/IK
``camp.maniskill``     stock ManiSkill tasks with their motion planner as expert, and the
                       drop-in agent for ManiSkill's own evaluation loops
``camp.distributed``   data-parallel training on several processes (torchrun)
=====================  =====================================================================
"""

__version__ = "0.1.0"

from camp import data  # noqa: E402,F401

# The estimators import torch and diffusers (seconds), the evaluation the simulators: load them
# on first use so that code that only reads datasets does not pay for it.
_LAZY = {"CAMP": "camp.policies.camp.policy", "DiffusionPolicy": "camp.policies.dp.policy",
         "PTP": "camp.policies.ptp.policy", "ACT": "camp.policies.act.policy",
         "NotFittedError": "camp.base", "RolloutPolicy": "camp.base", "load": "camp.base"}
_SUBMODULES = ("base", "distributed", "envs", "evaluation", "kinematics", "maniskill", "nn",
               "policies", "synthetic", "train_state", "training")


def __getattr__(name: str):
    import importlib

    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"camp.{name}")
    raise AttributeError(f"module 'camp' has no attribute {name!r}")
