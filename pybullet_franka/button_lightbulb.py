"""Button-Lightbulb in PyBullet: three spring-loaded buttons wired to three bulbs by a hidden mapping."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from memory_manip import button_lightbulb as D
from pybullet_franka.base import BulletTaskEnv, urdf_file

_GLASS_OFF = (0.78, 0.78, 0.8, 1.0)
_GLASS_ON = (1.0, 0.95, 0.35, 1.0)
_RED = (0.85, 0.1, 0.1, 1.0)
_GREY = (0.45, 0.45, 0.48, 1.0)
_CAP_MASS = 0.016  # kg, SAPIEN's default density on the cap's volume


def _panel_urdf() -> str:
    px, py, pz = D.PANEL_HALF
    cx, cy, cz = D.CAP_HALF
    links = [f'<link name="panel"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial><visual><origin xyz="0 0 {pz}"/><geometry><box size="{2*px} {2*py} {2*pz}"/>'
             f'</geometry><material name="panel"><color rgba="0.3 0.32 0.36 1"/></material></visual>'
             f'<collision><origin xyz="0 0 {pz}"/><geometry><box size="{2*px} {2*py} {2*pz}"/></geometry></collision>'
             f'</link>']
    for k in range(D.N_BUTTONS):
        y = (k - (D.N_BUTTONS - 1) / 2) * D.PITCH
        box = f'<geometry><box size="{2*cx} {2*cy} {2*cz}"/></geometry>'
        links.append(
            f'<link name="button_{k}"><inertial><mass value="{_CAP_MASS}"/>'
            f'<inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>'
            f'<visual>{box}<material name="cap"><color rgba="0.9 0.9 0.92 1"/></material></visual>'
            f'<collision>{box}</collision></link>'
            f'<joint name="press_{k}" type="prismatic"><parent link="panel"/><child link="button_{k}"/>'
            f'<origin xyz="0 {y} {D.CAP_REST_Z}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{-D.TRAVEL}" upper="0" effort="100" velocity="1"/></joint>')
    return '<?xml version="1.0"?><robot name="buttons">' + "".join(links) + "</robot>"


class ButtonLightbulbBullet(D.ButtonLightbulbRules, BulletTaskEnv):
    """Button-Lightbulb on PyBullet's Panda: the twin of ``MemoryManip/ButtonLightbulb-v1``.

    Everything the task is (layout, randomization, wiring, progress, activation, failure,
    expert plan, visible state) comes from :mod:`memory_manip.button_lightbulb`;
    see :class:`maniskill_tasks.button_lightbulb.ButtonLightbulbEnv` for the task's description,
    hidden state and aliasing argument. Here the caps are prismatic joints of a URDF panel with
    the task's travel as joint limits; a spring force (the definition's stiffness and damping,
    plus the cap's weight) is applied before every physics substep. A lit bulb turns bright
    yellow (TinyRenderer has no emission).
    """

    TASK_ID = "MemoryManipBullet/ButtonLightbulb-v1"

    def _build_task_scene(self) -> None:
        c = self.client
        self.panel = pb.loadURDF(urdf_file(_panel_urdf()), useFixedBase=True, physicsClientId=c)
        self.caps = list(range(D.N_BUTTONS))
        # no default velocity motors: the caps move under the spring and the fingers only
        pb.setJointMotorControlArray(self.panel, self.caps, pb.VELOCITY_CONTROL, forces=[0.0] * D.N_BUTTONS,
                                     physicsClientId=c)
        self.bulb_bases, self.bulbs = [], []
        for _ in range(D.N_BUTTONS):
            self.bulb_bases.append(self.shapes.body(
                [("cylinder", (D.BULB_BASE_RADIUS, D.BULB_BASE_HALF_H), (0, 0, D.BULB_BASE_HALF_H), _GREY)]))
            self.bulbs.append(self.shapes.body([("sphere", (D.BULB_RADIUS,), (0, 0, 0), _GLASS_OFF, False)]))
        self._lit_shown: np.ndarray | None = None

    def _place_task_scene(self) -> None:
        ep, c = self.episode, self.client
        pb.resetBasePositionAndOrientation(self.panel, [ep.panel_x, ep.center_y, 0.0], [0, 0, 0, 1], physicsClientId=c)
        for k in self.caps:
            pb.resetJointState(self.panel, k, 0.0, 0.0, physicsClientId=c)
        for j in range(D.N_BUTTONS):
            xy = D.bulb_xy(ep, j)
            self.shapes.set_pose(self.bulb_bases[j], [*xy, 0.0])
            self.shapes.set_pose(self.bulbs[j], [*xy, 2 * D.BULB_BASE_HALF_H + D.BULB_RADIUS])
        self._place_after_restore()

    def _place_after_restore(self) -> None:
        for j in range(D.N_BUTTONS):
            self.shapes.set_color(self.bulb_bases[j], _RED if j == self.episode.red else _GREY)

    def _apply_hidden(self) -> None:
        self._lit_shown = None
        self._show_lit()

    def _show_lit(self) -> None:
        lit = self.lit()
        if self._lit_shown is not None and np.array_equal(lit, self._lit_shown):
            return
        for j, bulb in enumerate(self.bulbs):
            self.shapes.set_color(bulb, _GLASS_ON if lit[j] else _GLASS_OFF)
        self._lit_shown = lit

    def _before_substep(self) -> None:
        st = pb.getJointStates(self.panel, self.caps, physicsClientId=self.client)
        q, v = np.array([s[0] for s in st]), np.array([s[1] for s in st])
        force = -D.SPRING_STIFFNESS * q - D.SPRING_DAMPING * v + _CAP_MASS * 9.81
        pb.setJointMotorControlArray(self.panel, self.caps, pb.TORQUE_CONTROL, forces=list(force),
                                     physicsClientId=self.client)

    def _after_control_step(self) -> None:
        super()._after_control_step()
        self._show_lit()

    def _articulation_bodies(self) -> dict[str, int]:
        return {"buttons": self.panel}

    def depressions(self) -> np.ndarray:
        """(3,) how far each button is pushed down (metres, 0 = released)."""
        st = pb.getJointStates(self.panel, self.caps, physicsClientId=self.client)
        return -np.array([s[0] for s in st])
