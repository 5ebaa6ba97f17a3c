"""CAMP: Compressed Action Memory Policy.

The policy library of the project: the dataset format (:mod:`camp.data`), the CAMP estimator and
its memoryless Diffusion Policy baseline, kinematics for absolute end-effector actions, and
evaluation.
"""

__version__ = "0.1.0"

from camp import data  # noqa: E402,F401

# The estimators import torch and diffusers (seconds); load them on first use so that code that
# only reads datasets or runs envs does not pay for it.
_LAZY = {"CAMP": "camp.estimator", "DiffusionPolicy": "camp.estimator",
         "NotFittedError": "camp.estimator", "RolloutPolicy": "camp.estimator"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'camp' has no attribute {name!r}")
