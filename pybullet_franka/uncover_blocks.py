"""Uncover-Blocks in PyBullet: three identical covers, a block under one."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from memory_manip import uncover_blocks as D
from pybullet_franka.base import BulletTaskEnv

_GREY = (0.6, 0.62, 0.66, 1)
_DARK = (0.2, 0.2, 0.22, 1)
_RED = (0.85, 0.1, 0.1, 1)
_COVER_DENSITY = 500.0
_BLOCK_DENSITY = 1000.0


class UncoverBlocksBullet(D.UncoverBlocksRules, BulletTaskEnv):
    """Uncover-Blocks on PyBullet's Panda: the twin of ``MemoryManip/UncoverBlocks-v1``.

    Layout, randomization, the hidden cover, progress, success, failure, the covers' shape and
    the expert plan come from :mod:`memory_manip.uncover_blocks`; see
    :class:`maniskill_tasks.uncover_blocks.UncoverBlocksEnv` for the description and the
    aliasing argument. Covers and block are free rigid bodies.
    """

    TASK_ID = "MemoryManipBullet/UncoverBlocks-v1"

    def _build_task_scene(self) -> None:
        parts = [("box", half, centre, _DARK if knob else _GREY) for centre, half, knob in D.cover_parts()]
        # a visual skirt 3 mm into the table: a cover rests on PyBullet's contact margin, a fraction
        # of a millimetre up, and the wrist camera saw red pixels of the block through that slit
        hx, hy, _ = D.COVER_HALF
        w = D.COVER_WALL
        for centre, half in (((hx - w / 2, 0, 0), (w / 2, hy, 0.003)), ((-hx + w / 2, 0, 0), (w / 2, hy, 0.003)),
                             ((0, hy - w / 2, 0), (hx, w / 2, 0.003)), ((0, -hy + w / 2, 0), (hx, w / 2, 0.003))):
            parts.append(("box", half, centre, _GREY, False))
        self.covers = [self.shapes.body(parts, density=_COVER_DENSITY) for _ in range(D.N_COVERS)]
        # friction anchors hold each of a resting cover's 16 wall contacts where it first touched:
        # without them the solver's leftover friction turned a cover slowly about z (4e-5 rad in
        # 100 steps), by an amount that changed with where the block lay
        for cover in self.covers:
            pb.changeDynamics(cover, -1, frictionAnchor=1, physicsClientId=self.client)
        h = D.BLOCK_HALF
        self.block = self.shapes.body([("box", (h, h, h), (0, 0, 0), _RED)], density=_BLOCK_DENSITY)

    def _place_task_scene(self) -> None:
        ep = self.episode
        for k, cover in enumerate(self.covers):
            self.shapes.set_pose(cover, [*D.cover_xy(ep, k), 0.0])
        self.shapes.set_pose(self.block, D.block_position(ep))

    def _actor_bodies(self) -> dict[str, int]:
        return {**{f"cover_{k}": c for k, c in enumerate(self.covers)}, "block": self.block}

    def cover_poses(self) -> np.ndarray:
        """(3, 7) world poses of the covers (rim centre position, quaternion wxyz)."""
        return np.stack([self.shapes.pose(c) for c in self.covers])

    def block_position(self) -> np.ndarray:
        """World position of the block's centre."""
        return self.shapes.pose(self.block)[:3]
