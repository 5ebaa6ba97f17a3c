"""Open-Door: three identical doors, one unlocked; push them one at a time until one opens."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from memory_manip import open_door as D

#: quaternion turning SAPIEN's cylinder x axis into the world's vertical z axis
_X_TO_Z = [np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0]
#: quaternion turning a revolute joint's x axis into -z: a positive angle swings the door's free
#: (-y) edge towards the robot (-x)
_X_TO_MINUS_Z = [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]


@register_env("MemoryManip/OpenDoor-v1", max_episode_steps=D.MAX_EPISODE_STEPS)
class OpenDoorEnv(D.OpenDoorRules, MemoryManipEnv):
    """Open-Door: pull three identical doors by their handles until the unlocked one swings open.

    **Description.** Three identical doors stand in a row in front of a Franka Panda, each on a
    vertical hinge post at its +y edge, opening outwards (towards the robot). Each has a handle
    on its front face near its free edge: a horizontal bar on two posts, 4.5 cm off the door.
    One door is unlocked; the hinges of the other two are locked and those doors do not move.
    A door rests against its stop when closed, so it cannot be pushed open: it opens by pulling
    its handle. The expert hooks its closed fingers behind the bar and pulls (contact through the
    handle and the hinge); a locked handle does not give, the guarded pull times out and the
    expert lets go and goes home; the unlocked door follows the hook, the hand turning with the
    bar along the door's arc.

    **Observation.** ``state``: the doors' hinge angles (3) and the row's position (2), plus
    proprioception; ``rgb``: third-person and wrist RGB plus proprioception (see the adapter).

    **Action.** 7-D absolute TCP target in the robot base frame (``pd_ee_pose``): position, XYZ
    Euler, gripper (1 open, -1 closed).

    **Hidden state.** Which door is unlocked (``privileged_info()["unlocked"]``); saved with the
    simulator state under ``get_state_dict()["task"]``.

    **Aliasing.** A locked door does not move, so after the expert has pulled one's handle and
    returned home the scene and the robot look as they did at the start (all doors closed, hand
    at home, gripper closed): the same observation, but at the start the expert may pull any
    handle and now it must pull one of the other two. Only memory of the failed pull tells them
    apart.

    **Success ("open").** The unlocked door's hinge angle reaches 0.5 rad (29 degrees; its free
    edge has swung ~5 cm towards the robot). No failure state (short-horizon control case).

    **Randomization.** The unlocked door (uniform over 3), the row's x and y (+-2 cm), the robot's
    initial joints (Gaussian, 0.02 rad).

    **Version.** v1: doors open towards the robot, by a handle bar that the expert hooks and
    pulls (v0: the doors opened away from the robot and the expert pushed the top of a door with
    closed fingers; its knob was decoration); cameras reframed.
    """

    def _build_task_scene(self, options: dict) -> None:
        builder = self.scene.create_articulation_builder()
        root = builder.create_link_builder()
        root.set_name("door_frame")
        post_mat = sapien.render.RenderMaterial(base_color=[0.35, 0.35, 0.38, 1])
        mats = {"door": sapien.render.RenderMaterial(base_color=[0.55, 0.75, 0.95, 1]),
                "handle": sapien.render.RenderMaterial(base_color=[0.15, 0.15, 0.15, 1])}
        for centre, radius, half_h in D.post_cylinders():
            post = sapien.Pose(p=list(centre), q=_X_TO_Z)
            root.add_cylinder_collision(pose=post, radius=radius, half_length=half_h)
            root.add_cylinder_visual(pose=post, radius=radius, half_length=half_h, material=post_mat)
        for k in range(D.N_DOORS):
            door = builder.create_link_builder(root)
            door.set_name(f"door_{k}")
            # the panel, then the handle: a bar on two posts, a hook gap between bar and door
            for c, hs, part in D.door_boxes():
                door.add_box_collision(pose=sapien.Pose(p=list(c)), half_size=list(hs))
                door.add_box_visual(pose=sapien.Pose(p=list(c)), half_size=list(hs), material=mats[part])
            door.set_joint_name(f"hinge_{k}")
            door.set_joint_properties(
                type="revolute",
                limits=[[0.0, D.MAX_ANGLE]],
                pose_in_parent=sapien.Pose(p=list(D.hinge_offset(k)), q=_X_TO_MINUS_Z),
                pose_in_child=sapien.Pose(q=_X_TO_MINUS_Z),
                friction=D.HINGE_FRICTION,
                damping=D.HINGE_DAMPING,
            )
        builder.initial_pose = sapien.Pose(p=[D.FRONT_X, 0.0, 0.0])
        self.doors = builder.build(name="doors", fix_root_link=True)

    def _place_task_scene(self) -> None:
        ep = self.episode
        self.doors.set_root_pose(Pose.create_from_pq(torch.tensor([[ep.front_x, ep.center_y, 0.0]])))
        self.doors.set_qpos(torch.zeros(1, D.N_DOORS))
        self.doors.set_qvel(torch.zeros(1, D.N_DOORS))

    def _apply_hidden(self) -> None:
        limits = D.door_limits(self.episode)
        for k, joint in enumerate(self.doors.active_joints):
            for j in joint._objs:
                j.limits = [limits[k].tolist()]

    def door_angles(self) -> np.ndarray:
        """(3,) hinge angles of the doors (radians, 0 = closed)."""
        return _np(self.doors.get_qpos())[0]
