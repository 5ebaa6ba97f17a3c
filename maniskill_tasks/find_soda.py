"""Find-Soda: identical closed drawers, a soda can in one; open them one at a time until it shows up."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from memory_manip import find_soda as D

_X_TO_Z = [np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0]  # turns SAPIEN's cylinder x axis upright
_YAW_PI = [0.0, 0.0, 0.0, 1.0]  # turns a prismatic joint's +x axis to -x (towards the robot)


@register_env("MemoryManip/FindSoda-v1", max_episode_steps=D.MAX_EPISODE_STEPS)
class FindSodaEnv(D.FindSodaRules, MemoryManipEnv):
    """Find-Soda: find the soda can in one of three identical closed drawers.

    **Description.** A cabinet with three identical drawers (side by side, opening towards the
    robot) stands on the table; a red soda can stands in one drawer. A closed cabinet is sealed:
    top plate, dividers and back wall, and front panels a pitch wide that cover the dividers'
    front edges, so no camera sees into a closed drawer. The drawers are trays with low walls, so
    once one is pulled out its content stands in full view. The robot opens drawers by hooking
    its closed fingers behind a drawer's handle bar and pulling.

    **Observation.** ``state``: the drawers' openings (3), the soda's position (3, zeros while it
    cannot be seen) and a visibility flag (1), the cabinet's position (2), plus proprioception;
    ``rgb``: third-person and wrist RGB plus proprioception.

    **Action.** 7-D absolute TCP target in the robot base frame (``pd_ee_pose``).

    **Hidden state.** Which drawer holds the soda, and which drawers were already opened and shut
    again (task progress); both saved with the simulator state under ``get_state_dict()["task"]``.

    **Aliasing.** An empty drawer that has been opened and shut again looks exactly like one that
    was never opened. After the expert has checked one drawer and returned home, the scene and the
    robot look as they did at the start; at the start any drawer is a fine next choice, now the
    checked one is not. Only memory of the earlier opening tells the two apart.

    **Success.** The soda's drawer is pulled out at least 7 cm (the soda visible); the soda need
    not be taken out. **Failure** (``"reopened_empty_drawer"``): a drawer found empty and shut is
    opened again.

    **Randomization.** The soda's drawer (uniform over 3), the cabinet's x and y (+-2 cm), the
    robot's initial joints (Gaussian, 0.02 rad).

    **Version.** v1: the front panels cover the dividers (v0's panels were a drawer wide, and
    through the slits beside the dividers the soda inside a closed drawer showed in 1-5 pixels
    of a camera in 13 of 20 seeds); trays with 5.5 cm walls (v0: 10 cm); third camera above the
    cabinet's far side, looking down at the pulled-out drawer past the hand (v0 looked from
    behind the arm, which hid the open drawer).
    """

    def _build_task_scene(self, options: dict) -> None:
        shell = sapien.render.RenderMaterial(base_color=[0.85, 0.85, 0.8, 1])
        mats = {"tray": sapien.render.RenderMaterial(base_color=[0.55, 0.75, 0.95, 1]),
                "handle": sapien.render.RenderMaterial(base_color=[0.15, 0.15, 0.15, 1])}

        def box(link, centre, half, mat):
            pose = sapien.Pose(p=list(centre))
            link.add_box_collision(pose=pose, half_size=list(half))
            link.add_box_visual(pose=pose, half_size=list(half), material=mat)

        builder = self.scene.create_articulation_builder()
        root = builder.create_link_builder()
        root.set_name("cabinet")
        for centre, half in D.cabinet_boxes():
            box(root, centre, half, shell)
        for k in range(D.N_DRAWERS):
            dr = builder.create_link_builder(root)
            dr.set_name(f"drawer_{k}")
            # link frame = the cabinet frame translated to this drawer's centre line
            for centre, half, part in D.drawer_boxes():
                box(dr, centre, half, mats[part])
            dr.set_joint_name(f"slide_{k}")
            dr.set_joint_properties(
                type="prismatic",
                limits=[[0.0, D.TRAVEL]],
                pose_in_parent=sapien.Pose(p=[0.0, D.drawer_offset(k), 0.0], q=_YAW_PI),
                pose_in_child=sapien.Pose(q=_YAW_PI),
                friction=D.DRAWER_FRICTION,
                damping=D.DRAWER_DAMPING,
            )
        builder.initial_pose = sapien.Pose(p=[D.FRONT_X, 0.0, 0.0])
        self.cabinet = builder.build(name="cabinet", fix_root_link=True)

        sb = self.scene.create_actor_builder()
        sb.add_cylinder_collision(pose=sapien.Pose(q=_X_TO_Z), radius=D.SODA_RADIUS, half_length=D.SODA_HALF_HEIGHT)
        sb.add_cylinder_visual(pose=sapien.Pose(q=_X_TO_Z), radius=D.SODA_RADIUS, half_length=D.SODA_HALF_HEIGHT,
                               material=sapien.render.RenderMaterial(base_color=[0.85, 0.1, 0.1, 1]))
        sb.initial_pose = sapien.Pose(p=[D.FRONT_X + D.SODA_X_IN_DRAWER, 0.0, 0.06])
        self.soda = sb.build(name="soda")

    def _place_task_scene(self) -> None:
        ep = self.episode
        self.cabinet.set_root_pose(Pose.create_from_pq(torch.tensor([[ep.front_x, ep.center_y, 0.0]])))
        self.cabinet.set_qpos(torch.zeros(1, D.N_DRAWERS))
        self.cabinet.set_qvel(torch.zeros(1, D.N_DRAWERS))
        self.soda.set_pose(Pose.create_from_pq(torch.tensor(D.soda_position(ep)[None], dtype=torch.float32)))
        self.soda.set_linear_velocity(torch.zeros(1, 3))
        self.soda.set_angular_velocity(torch.zeros(1, 3))

    def openings(self) -> np.ndarray:
        """(3,) how far each drawer is pulled out (metres)."""
        return _np(self.cabinet.get_qpos())[0]

    def soda_position(self) -> np.ndarray:
        """World position of the soda can's centre."""
        return _np(self.soda.pose.p)[0]
