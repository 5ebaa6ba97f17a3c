"""Open-Door in PyBullet: three identical doors, one unlocked, opened by pulling their handles."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from memory_manip import open_door as D
from pybullet_franka.base import BulletTaskEnv, articulation_urdf, brake_joints, urdf_file

_POST = (0.35, 0.35, 0.38, 1)
_COLOURS = {"door": (0.55, 0.75, 0.95, 1), "handle": (0.15, 0.15, 0.15, 1)}


def _doors_urdf() -> str:
    door = [("box", half, centre, _COLOURS[part]) for centre, half, part in D.door_boxes()]
    links = [dict(name=f"door_{k}", parts=door, type="revolute", axis=(0, 0, -1), origin=tuple(D.hinge_offset(k)),
                  limits=(0.0, D.MAX_ANGLE)) for k in range(D.N_DOORS)]
    posts = [("cylinder", (r, h), centre, _POST) for centre, r, h in D.post_cylinders()]
    return articulation_urdf("doors", posts, links)


class OpenDoorBullet(D.OpenDoorRules, BulletTaskEnv):
    """Open-Door on PyBullet's Panda: the twin of ``MemoryManip/OpenDoor-v1``.

    Layout, randomization, the hidden unlocked door, success, visible state, the doors' and
    handles' boxes, the posts, the hinges' friction and damping, the camera and the expert plan
    come from :mod:`memory_manip.open_door`; see :class:`maniskill_tasks.open_door.OpenDoorEnv`
    for the description and the aliasing argument. The doors are revolute links of a fixed-base
    URDF; a locked door's hinge limits are ``[0, 0]`` (:func:`memory_manip.open_door.door_limits`).
    """

    TASK_ID = "MemoryManipBullet/OpenDoor-v1"

    def _build_task_scene(self) -> None:
        self.doors = pb.loadURDF(urdf_file(_doors_urdf()), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                                 physicsClientId=self.client)
        self.hinges = list(range(D.N_DOORS))

    def _place_task_scene(self) -> None:
        ep, c = self.episode, self.client
        pb.resetBasePositionAndOrientation(self.doors, [ep.front_x, ep.center_y, 0.0], [0, 0, 0, 1], physicsClientId=c)
        for j in self.hinges:
            pb.resetJointState(self.doors, j, 0.0, 0.0, physicsClientId=c)

    def _apply_hidden(self) -> None:
        for j, (lo, hi) in zip(self.hinges, D.door_limits(self.episode)):
            pb.changeDynamics(self.doors, j, jointLowerLimit=float(lo), jointUpperLimit=float(hi),
                              physicsClientId=self.client)

    def _before_substep(self) -> None:
        brake_joints(self.client, self.doors, self.hinges, D.HINGE_FRICTION, D.HINGE_DAMPING)

    def _articulation_bodies(self) -> dict[str, int]:
        return {"doors": self.doors}

    def door_angles(self) -> np.ndarray:
        """(3,) hinge angles of the doors (radians, 0 = closed)."""
        st = pb.getJointStates(self.doors, self.hinges, physicsClientId=self.client)
        return np.array([s[0] for s in st])
