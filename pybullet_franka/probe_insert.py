"""Probe-Insert in PyBullet: a peg and three identical holes, only one deep."""

from __future__ import annotations

import numpy as np

from memory_manip import probe_insert as D
from pybullet_franka.base import BulletTaskEnv

_WOOD = (0.75, 0.62, 0.45, 1)
_DARK = (0.12, 0.1, 0.08, 1)
_ORANGE = (0.95, 0.5, 0.1, 1)
_PARKED_Z = -1.0  # where a deep hole's plug waits: under the table, out of every view
_PEG_DENSITY = 600.0
_PEG_FRICTION = 1.5


class ProbeInsertBullet(D.ProbeInsertRules, BulletTaskEnv):
    """Probe-Insert on PyBullet's Panda: the twin of ``MemoryManip/ProbeInsert-v1``.

    Layout, randomization, hidden deep hole, progress, success, failure and the expert plan come
    from :mod:`memory_manip.probe_insert`, the fixture's boxes and the plugs'
    size too; see :class:`maniskill_tasks.probe_insert.ProbeInsertEnv` for the description and
    the aliasing argument. The fixture and the plugs are static bodies; a shallow hole's plug
    fills it up to its floor, the deep hole's plug is parked under the table. The peg is a
    one-link multibody, so its contacts are solved together with the fingers': as a rigid body
    pushed onto a floor by the multibody hand it sank 1-2 cm into the floor and tipped in the
    grasp (4 of 10 seeds failed).
    """

    TASK_ID = "MemoryManipBullet/ProbeInsert-v1"

    def _build_task_scene(self) -> None:
        self.fixture = self.shapes.body([("box", half, centre, _WOOD if solid else _DARK, solid)
                                         for centre, half, solid in D.fixture_boxes()])
        self.plugs = [self.shapes.body([("box", D.PLUG_HALF, (0, 0, 0), (0, 0, 0, 0))], pos=(0, 0, _PARKED_Z - k))
                      for k in range(D.N_HOLES)]
        self.peg = self.shapes.body([("box", D.PEG_HALF, (0, 0, 0), _ORANGE)], density=_PEG_DENSITY,
                                    friction=_PEG_FRICTION, maximal=False)

    def _place_task_scene(self) -> None:
        ep = self.episode
        self.shapes.set_pose(self.peg, [ep.peg_x, ep.peg_y, D.PEG_HALF[2]])
        self._place_after_restore()

    def _place_after_restore(self) -> None:
        self.shapes.set_pose(self.fixture, [self.episode.fixture_x, self.episode.fixture_y, 0.0])

    def _apply_hidden(self) -> None:
        floors = D.hole_floors(self.episode)
        for k, plug in enumerate(self.plugs):
            z = D.SHALLOW_FLOOR / 2 if floors[k] > D.DEEP_FLOOR else _PARKED_Z - k
            self.shapes.set_pose(plug, [*D.hole_xy(self.episode, k), z])

    def _actor_bodies(self) -> dict[str, int]:
        return {"peg": self.peg}

    def peg_pose(self) -> np.ndarray:
        """(7,) world pose of the peg (centre position, quaternion wxyz)."""
        return self.shapes.pose(self.peg)
