"""Button-Lightbulb: three buttons wired to three bulbs by a hidden mapping; activate the red-base bulb."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from memory_manip import button_lightbulb as D

_X_TO_Z = [np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0]  # turns SAPIEN's joint/cylinder x axis upright
_GLASS_OFF = [0.78, 0.78, 0.8, 1.0]
_GLASS_ON = [1.0, 0.92, 0.25, 1.0]
_GLOW = [4.0, 3.5, 0.8, 1.0]
_RED = [0.85, 0.1, 0.1, 1.0]
_GREY = [0.45, 0.45, 0.48, 1.0]


@register_env("MemoryManip/ButtonLightbulb-v1", max_episode_steps=D.MAX_EPISODE_STEPS)
class ButtonLightbulbEnv(D.ButtonLightbulbRules, MemoryManipEnv):
    """Button-Lightbulb: find which button lights the red-base bulb, then activate it.

    **Description.** Three identical spring-loaded push buttons sit on a panel; behind them stand
    three bulbs, one on a red base, two on grey bases. Each button is wired to one bulb (a hidden
    permutation); a bulb glows yellow (brighter colour and emission, visible in both cameras) for
    as long as its button is held down, and goes dark when it is released.

    **Observation.** ``state``: the buttons' depressions (3, metres), which bulbs glow (3), which
    bulb has the red base (3, one-hot) and the panel's position (2), plus proprioception; ``rgb``:
    third-person and wrist RGB plus proprioception.

    **Action.** 7-D absolute TCP target in the robot base frame (``pd_ee_pose``).

    **Hidden state.** The wiring (``privileged_info()["mapping"]``) and task progress (which
    buttons were probed, how long each has been held); saved with the simulator state under
    ``get_state_dict()["task"]``.

    **Aliasing.** Bulbs are momentary, so once a probed button springs back up the scene looks as
    it did before the probe. Right after the expert lifts its hand from a probe, the observation
    is the same whether that probe lit a grey-base bulb (next: go home and try another button) or
    the red-base bulb (next: press the same button again and hold it). Likewise, after a failed
    probe and the return home the picture equals the start, but the probed button is now the one
    not to press. Only memory of what the probes showed tells these apart.

    **Success (activation).** The red-base bulb's button is held pressed (>= 5 mm of its 12 mm
    travel) for 15 consecutive control steps (0.75 s). The expert's probes are short presses of at
    most ~9 steps, so a probe never counts as an activation. **Failure**
    (``"repressed_wrong_button"``): a button whose probe lit a grey-base bulb is pressed again.

    **Randomization.** The wiring (uniform over the 6 permutations), which bulb has the red base
    (uniform over 3), the panel's x and y (+-2 cm), the robot's initial joints (Gaussian, 0.02 rad).

    **Version.** v1: the expert finishes and holds its activation press when its guard stopped it
    short (in v0 a hand lagging on the way down could end the long press after 4 pressed steps,
    no activation); third camera in front of the bulbs.
    """

    def _build_task_scene(self, options: dict) -> None:
        panel_mat = sapien.render.RenderMaterial(base_color=[0.3, 0.32, 0.36, 1])
        cap_mat = sapien.render.RenderMaterial(base_color=[0.9, 0.9, 0.92, 1])
        builder = self.scene.create_articulation_builder()
        root = builder.create_link_builder()
        root.set_name("panel")
        pose = sapien.Pose(p=[0, 0, D.PANEL_HALF[2]])
        root.add_box_collision(pose=pose, half_size=list(D.PANEL_HALF))
        root.add_box_visual(pose=pose, half_size=list(D.PANEL_HALF), material=panel_mat)
        for k in range(D.N_BUTTONS):
            y = (k - (D.N_BUTTONS - 1) / 2) * D.PITCH
            cap = builder.create_link_builder(root)
            cap.set_name(f"button_{k}")
            cap.add_box_collision(half_size=list(D.CAP_HALF))
            cap.add_box_visual(half_size=list(D.CAP_HALF), material=cap_mat)
            cap.set_joint_name(f"press_{k}")
            # the joint's x axis turned to +z: qpos is the cap's height change (negative = pressed)
            cap.set_joint_properties(
                type="prismatic",
                limits=[[-D.TRAVEL, 0.0]],
                pose_in_parent=sapien.Pose(p=[0.0, y, D.CAP_REST_Z], q=_X_TO_Z),
                pose_in_child=sapien.Pose(q=_X_TO_Z),
                friction=0.0,
                damping=0.0,
            )
        builder.initial_pose = sapien.Pose(p=[D.PANEL_X, 0.0, 0.0])
        self.panel = builder.build(name="buttons", fix_root_link=True)
        for joint in self.panel.active_joints:
            # the spring that pushes a released cap back up
            joint.set_drive_properties(D.SPRING_STIFFNESS, D.SPRING_DAMPING)
            joint.set_drive_target(0.0)

        self.bulb_bases, self.bulbs, self._glass = [], [], []
        for j in range(D.N_BUTTONS):
            bb = self.scene.create_actor_builder()
            cyl = sapien.Pose(p=[0, 0, D.BULB_BASE_HALF_H], q=_X_TO_Z)
            bb.add_cylinder_collision(pose=cyl, radius=D.BULB_BASE_RADIUS, half_length=D.BULB_BASE_HALF_H)
            bb.add_cylinder_visual(pose=cyl, radius=D.BULB_BASE_RADIUS, half_length=D.BULB_BASE_HALF_H,
                                   material=sapien.render.RenderMaterial(base_color=_GREY))
            bb.initial_pose = sapien.Pose(p=[D.PANEL_X + D.BULB_X_OFFSET, (j - 1) * D.PITCH, 0.0])
            self.bulb_bases.append(bb.build_kinematic(name=f"bulb_base_{j}"))
            gb = self.scene.create_actor_builder()
            glass = sapien.render.RenderMaterial(base_color=_GLASS_OFF)
            gb.add_sphere_visual(radius=D.BULB_RADIUS, material=glass)
            gb.initial_pose = sapien.Pose(p=[D.PANEL_X + D.BULB_X_OFFSET, (j - 1) * D.PITCH,
                                             2 * D.BULB_BASE_HALF_H + D.BULB_RADIUS])
            self.bulbs.append(gb.build_kinematic(name=f"bulb_{j}"))
        self._lit_shown: np.ndarray | None = None

    @staticmethod
    def _materials(actor) -> list:
        out = []
        for entity in actor._objs:
            comp = entity.find_component_by_type(sapien.render.RenderBodyComponent)
            out += [s.material for s in comp.render_shapes]
        return out

    def _place_task_scene(self) -> None:
        ep = self.episode
        self.panel.set_root_pose(Pose.create_from_pq(torch.tensor([[ep.panel_x, ep.center_y, 0.0]], dtype=torch.float32)))
        self.panel.set_qpos(torch.zeros(1, D.N_BUTTONS))
        self.panel.set_qvel(torch.zeros(1, D.N_BUTTONS))
        for j in range(D.N_BUTTONS):
            xy = D.bulb_xy(ep, j)
            self.bulb_bases[j].set_pose(Pose.create_from_pq(torch.tensor([[*xy, 0.0]], dtype=torch.float32)))
            self.bulbs[j].set_pose(Pose.create_from_pq(
                torch.tensor([[*xy, 2 * D.BULB_BASE_HALF_H + D.BULB_RADIUS]], dtype=torch.float32)))
            for m in self._materials(self.bulb_bases[j]):
                m.set_base_color(_RED if j == ep.red else _GREY)

    def _apply_hidden(self) -> None:
        self._show_lit()

    def _show_lit(self) -> None:
        """Colour the bulbs that glow now (only when that changes: materials are shared with the renderer)."""
        lit = self.lit()
        if self._lit_shown is not None and np.array_equal(lit, self._lit_shown):
            return
        for j, bulb in enumerate(self.bulbs):
            for m in self._materials(bulb):
                m.set_base_color(_GLASS_ON if lit[j] else _GLASS_OFF)
                m.set_emission(_GLOW if lit[j] else [0.0, 0.0, 0.0, 1.0])
        self._lit_shown = lit

    def _after_control_step(self) -> None:
        super()._after_control_step()
        self._show_lit()

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        super()._set_task_vectors(vecs)
        for j in range(D.N_BUTTONS):
            for m in self._materials(self.bulb_bases[j]):
                m.set_base_color(_RED if j == self.episode.red else _GREY)

    def depressions(self) -> np.ndarray:
        """(3,) how far each button is pushed down (metres, 0 = released)."""
        return -_np(self.panel.get_qpos())[0]
