"""Block-Swap in PyBullet: swap a red and a blue cube through a buffer; the places are unmarked."""

from __future__ import annotations

import numpy as np

from memory_manip import block_swap as D
from pybullet_franka.base import BulletTaskEnv

_RED = (0.85, 0.1, 0.1, 1)
_BLUE = (0.1, 0.25, 0.9, 1)
_YELLOW = (0.95, 0.85, 0.2, 1)
_CUBE_DENSITY = 1000.0  # SAPIEN's default, as in the ManiSkill task
_MARKER_HALF_Z = 0.0005


class BlockSwapBullet(D.BlockSwapRules, BulletTaskEnv):
    """Block-Swap on PyBullet's Panda: the twin of ``MemoryManip/BlockSwap-v1``.

    Layout, randomization, the hidden places and assignment, success, failure, visible state,
    the camera and the expert plan come from :mod:`memory_manip.block_swap`; see
    :class:`maniskill_tasks.block_swap.BlockSwapEnv` for the description and the aliasing
    argument. The cubes are free boxes; the buffer marker is drawn only (no collision).
    """

    TASK_ID = "MemoryManipBullet/BlockSwap-v1"

    def _build_task_scene(self) -> None:
        h = D.CUBE_HALF
        self.red = self.shapes.body([("box", (h, h, h), (0, 0, 0), _RED)], density=_CUBE_DENSITY)
        self.blue = self.shapes.body([("box", (h, h, h), (0, 0, 0), _BLUE)], density=_CUBE_DENSITY)
        self.buffer_marker = self.shapes.body(
            [("box", (D.MARKER_HALF, D.MARKER_HALF, _MARKER_HALF_Z), (0, 0, 0), _YELLOW, False)])

    def _place_task_scene(self) -> None:
        ep = self.episode
        self.shapes.set_pose(self.buffer_marker, [*ep.slot_xy(2), _MARKER_HALF_Z])
        for cube, uid in (("red", self.red), ("blue", self.blue)):
            self.shapes.set_pose(uid, [*ep.slot_xy(ep.start_slot(cube)), D.CUBE_HALF])

    def _actor_bodies(self) -> dict[str, int]:
        return {"red_cube": self.red, "blue_cube": self.blue}

    def cube_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World poses (position, quaternion wxyz; 7 each) of the red and the blue cube."""
        return self.shapes.pose(self.red), self.shapes.pose(self.blue)
