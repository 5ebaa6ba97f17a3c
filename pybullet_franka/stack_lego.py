"""Stack-Lego in PyBullet: two blocks that look the same, only one stacks on the base's stud."""

from __future__ import annotations

import numpy as np

from memory_manip import stack_lego as D
from pybullet_franka.base import BulletTaskEnv

_GREY = (0.55, 0.55, 0.6, 1)
_GREEN = (0.15, 0.65, 0.3, 1)
_BLOCK_DENSITY = 400.0
_BLOCK_FRICTION = 1.0


class StackLegoBullet(D.StackLegoRules, BulletTaskEnv):
    """Stack-Lego on PyBullet's Panda: the twin of ``MemoryManip/StackLego-v1``.

    Layout, randomization, the hidden stackable block, progress, success, failure, the blocks'
    collision boxes and the expert plan come from :mod:`memory_manip.stack_lego`;
    see :class:`maniskill_tasks.stack_lego.StackLegoEnv` for the description and the aliasing
    argument. The world is rebuilt at every reset, so the hidden variable picks which block gets
    the hollow collision bottom when the blocks are created; both look like the same cube.
    """

    TASK_ID = "MemoryManipBullet/StackLego-v1"

    def _build_task_scene(self) -> None:
        self.base = self.shapes.body([("box", D.BASE_HALF, (0, 0, D.BASE_HALF[2]), _GREY),
                                      ("sphere", (D.STUD_RADIUS,), (0, D.STUD_OFFSET_Y, D.BASE_TOP), _GREY)])
        h = D.BLOCK_HALF
        self.blocks = []
        for k in range(D.N_BLOCKS):
            parts = [("box", half, centre, _GREEN, True) for centre, half in
                     D.block_collision_boxes(hollow=k == self.episode.good)]
            # the same plain cube is drawn for both (the cavity faces the table, out of view)
            for i, p in enumerate(parts):
                parts[i] = p[:3] + ((0, 0, 0, 0), True)
            parts.append(("box", (h, h, h), (0, 0, h), _GREEN, False))
            # the same mass and inertia for both, so the hidden bottom changes nothing but the contacts
            self.blocks.append(self.shapes.body(parts, density=_BLOCK_DENSITY, friction=_BLOCK_FRICTION,
                                                mass_properties=(D.BLOCK_MASS, (0, 0, h), D.block_inertia())))
        self._built_good = self.episode.good

    def _place_task_scene(self) -> None:
        ep = self.episode
        for k, blk in enumerate(self.blocks):
            self.shapes.set_pose(blk, [*D.block_spot(ep, k), 0.0])
        self._place_after_restore()

    def _place_after_restore(self) -> None:
        self.shapes.set_pose(self.base, [*D.base_xy(self.episode), 0.0])

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        if D.StackLegoEpisode.from_vector(vecs["episode"]).good != self._built_good:
            raise RuntimeError("Stack-Lego: this state's hidden variable needs the other block geometry; reset with "
                               "the recorded episode's seed (and options) before restoring its state")
        super()._set_task_vectors(vecs)

    def _actor_bodies(self) -> dict[str, int]:
        return {f"block_{k}": b for k, b in enumerate(self.blocks)}

    def block_poses(self) -> np.ndarray:
        """(2, 7) world poses of the blocks (bottom face centre, quaternion wxyz)."""
        return np.stack([self.shapes.pose(b) for b in self.blocks])
