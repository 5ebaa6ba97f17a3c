"""Probe-Insert: a peg and three identical holes, only one deep; probe them until the peg goes in."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from memory_manip import probe_insert as D

#: where the deep hole's plug is parked: far below the table, out of every camera's view
_PARKED_Z = -1.0


@register_env("MemoryManip/ProbeInsert-v1", max_episode_steps=D.MAX_EPISODE_STEPS)
class ProbeInsertEnv(D.ProbeInsertRules, MemoryManipEnv):
    """Probe-Insert: find the one hole of three that takes the peg at full depth.

    **Description.** An orange square peg (2 x 2 x 10 cm) stands on the table beside a fixture
    with three identical square holes (3.1 cm wide, 6 cm tall rims). Two holes hide a floor 2.5 cm
    below the rim that stops the peg; one goes down to the table. Every hole shows the same dark
    floor 2.5 cm down (a visual-only plate in the deep one, which the peg passes through), so
    the holes look the same from any camera. The robot grasps the peg, lowers it into a hole, feels
    the stop, pulls it out and tries the next.

    **Observation.** ``state``: the peg's pose (7: position, quaternion wxyz) and the fixture's
    xy (2), plus proprioception; ``rgb``: third-person and wrist RGB plus proprioception.

    **Action.** 7-D absolute TCP target in the robot base frame (``pd_ee_pose``).

    **Hidden state.** Which hole is deep (the collision plugs of the other two), and which holes
    were already probed and left (task progress); saved with the simulator state (the plugs'
    poses and ``get_state_dict()["task"]``).

    **Aliasing.** A shallow hole shows nothing after the peg has left it. After the expert has
    probed one shallow hole and returned to its ready pose with the peg in hand, the scene and the
    robot look as they did when it first reached the ready pose; the first time any hole is a fine
    target, now the probed one is not. Only memory of the failed probe tells the two apart.

    **Success.** The peg's lower end is less than 1.5 cm above the table inside the deep hole
    (inserted at least 4.5 cm; a shallow hole stops it at 3.5 cm). **Failure**
    (``"reprobed_hole"``): the peg enters (1 cm) a hole it has already probed and left.

    **Contact.** The shallow floors are solid 3.5 cm kinematic blocks and the peg comes down at
    most 4 mm per control step (8 cm/s), so PhysX stops it at the floor without tunnelling; the
    expert's push past the floor lasts two control steps before it times out, which keeps the
    grasp from slipping (the peg's and the fingers' friction is high).

    **Randomization.** The deep hole (uniform over 3), the fixture's and the peg's xy
    (+-1.5 cm each), the robot's initial joints (Gaussian, 0.02 rad).

    **Version.** v1: third camera low in front of the fixture, so the peg's depth in a hole shows
    (how much of it stands above the rim).
    """

    def _build_task_scene(self, options: dict) -> None:
        wood = sapien.render.RenderMaterial(base_color=[0.75, 0.62, 0.45, 1])
        dark = sapien.render.RenderMaterial(base_color=[0.12, 0.1, 0.08, 1])
        fb = self.scene.create_actor_builder()
        for centre, half, solid in D.fixture_boxes():
            pose = sapien.Pose(p=list(centre))
            if solid:
                fb.add_box_collision(pose=pose, half_size=list(half))
            fb.add_box_visual(pose=pose, half_size=list(half), material=wood if solid else dark)
        fb.initial_pose = sapien.Pose(p=[D.FIXTURE_X, D.FIXTURE_Y, 0.0])
        self.fixture = fb.build_kinematic(name="fixture")

        self.plugs = []
        for k, y in enumerate(D.hole_offsets()):
            pb = self.scene.create_actor_builder()
            pb.add_box_collision(half_size=list(D.PLUG_HALF))
            pb.initial_pose = sapien.Pose(p=[D.FIXTURE_X, D.FIXTURE_Y + y, _PARKED_Z - k])
            self.plugs.append(pb.build_kinematic(name=f"plug_{k}"))

        grip = sapien.pysapien.physx.PhysxMaterial(1.5, 1.5, 0.0)
        peg = self.scene.create_actor_builder()
        peg.add_box_collision(half_size=list(D.PEG_HALF), material=grip, density=600)
        peg.add_box_visual(half_size=list(D.PEG_HALF),
                           material=sapien.render.RenderMaterial(base_color=[0.95, 0.5, 0.1, 1]))
        peg.initial_pose = sapien.Pose(p=[*D.PEG_XY, D.PEG_HALF[2]])
        self.peg = peg.build(name="peg")

    def _place_task_scene(self) -> None:
        ep = self.episode
        self.fixture.set_pose(Pose.create_from_pq(torch.tensor([[ep.fixture_x, ep.fixture_y, 0.0]], dtype=torch.float32)))
        self.peg.set_pose(Pose.create_from_pq(torch.tensor([[ep.peg_x, ep.peg_y, D.PEG_HALF[2]]], dtype=torch.float32)))
        self.peg.set_linear_velocity(torch.zeros(1, 3))
        self.peg.set_angular_velocity(torch.zeros(1, 3))

    def _apply_hidden(self) -> None:
        floors = D.hole_floors(self.episode)
        for k, plug in enumerate(self.plugs):
            z = D.SHALLOW_FLOOR / 2 if floors[k] > D.DEEP_FLOOR else _PARKED_Z - k
            plug.set_pose(Pose.create_from_pq(torch.tensor([[*D.hole_xy(self.episode, k), z]], dtype=torch.float32)))

    def peg_pose(self) -> np.ndarray:
        """(7,) world pose of the peg (centre position, quaternion wxyz)."""
        return _np(self.peg.pose.raw_pose)[0]
