"""CAMP: Compressed Action Memory Policy.

The policy library of the project: the dataset format (:mod:`camp.data`), the CAMP estimator and
its memoryless Diffusion Policy baseline, kinematics for absolute end-effector actions, and
evaluation.
"""

__version__ = "0.1.0"

from camp import data  # noqa: E402,F401
