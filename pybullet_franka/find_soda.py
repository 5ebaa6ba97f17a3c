"""Find-Soda in PyBullet: three identical closed drawers, a soda can in one."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from memory_manip import find_soda as D
from pybullet_franka.base import BulletTaskEnv, articulation_urdf, brake_joints, urdf_file

_SHELL = (0.85, 0.85, 0.8, 1)
_COLOURS = {"tray": (0.55, 0.75, 0.95, 1), "handle": (0.15, 0.15, 0.15, 1)}
_RED = (0.85, 0.1, 0.1, 1)
_SODA_DENSITY = 1000.0  # SAPIEN's default, as in the ManiSkill task


def _cabinet_urdf() -> str:
    drawer = [("box", half, centre, _COLOURS[part]) for centre, half, part in D.drawer_boxes()]
    links = [dict(name=f"drawer_{k}", parts=drawer, type="prismatic", axis=(-1, 0, 0),
                  origin=(0.0, D.drawer_offset(k), 0.0), limits=(0.0, D.TRAVEL)) for k in range(D.N_DRAWERS)]
    return articulation_urdf("cabinet", [("box", half, centre, _SHELL) for centre, half in D.cabinet_boxes()], links)


class FindSodaBullet(D.FindSodaRules, BulletTaskEnv):
    """Find-Soda on PyBullet's Panda: the twin of ``MemoryManip/FindSoda-v1``.

    Layout, randomization, the hidden drawer, progress, success, failure, visible state, the
    cabinet's and drawers' boxes, the slides' friction and damping, the camera and the expert
    plan come from :mod:`memory_manip.find_soda`; see
    :class:`maniskill_tasks.find_soda.FindSodaEnv` for the description and the aliasing
    argument. The cabinet is a fixed-base URDF articulation with three prismatic drawers (the
    cabinet's own links do not collide with each other, as in SAPIEN); the can is a free
    cylinder that rides in its drawer.
    """

    TASK_ID = "MemoryManipBullet/FindSoda-v1"

    def _build_task_scene(self) -> None:
        c = self.client
        self.cabinet = pb.loadURDF(urdf_file(_cabinet_urdf()), useFixedBase=True,
                                   flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        self.slides = list(range(D.N_DRAWERS))
        self.soda = self.shapes.body([("cylinder", (D.SODA_RADIUS, D.SODA_HALF_HEIGHT), (0, 0, 0), _RED)],
                                     density=_SODA_DENSITY)

    def _place_task_scene(self) -> None:
        ep, c = self.episode, self.client
        pb.resetBasePositionAndOrientation(self.cabinet, [ep.front_x, ep.center_y, 0.0], [0, 0, 0, 1],
                                           physicsClientId=c)
        for j in self.slides:
            pb.resetJointState(self.cabinet, j, 0.0, 0.0, physicsClientId=c)
        # on the floor itself: PyBullet's contact needs no clearance, and the can's 1 mm drop slid
        # its drawer out by 3 micrometres (a camera pixel changed: the soda's drawer showed)
        self.shapes.set_pose(self.soda, D.soda_position(ep) - [0.0, 0.0, D.SODA_CLEARANCE])

    def _before_substep(self) -> None:
        brake_joints(self.client, self.cabinet, self.slides, D.DRAWER_FRICTION, D.DRAWER_DAMPING)

    def _actor_bodies(self) -> dict[str, int]:
        return {"soda": self.soda}

    def _articulation_bodies(self) -> dict[str, int]:
        return {"cabinet": self.cabinet}

    def openings(self) -> np.ndarray:
        """(3,) how far each drawer is pulled out (metres)."""
        st = pb.getJointStates(self.cabinet, self.slides, physicsClientId=self.client)
        return np.array([s[0] for s in st])

    def soda_position(self) -> np.ndarray:
        """World position of the soda can's centre."""
        return self.shapes.pose(self.soda)[:3]
