"""Probe-Insert: a peg and three identical holes, only one deep; probe them until the peg goes in."""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from maniskill_tasks.definitions import probe_insert as D

#: where the deep hole's plug is parked: far below the table, out of every camera's view
_PARKED_Z = -1.0


@register_env("MemoryManip/ProbeInsert-v0", max_episode_steps=D.MAX_EPISODE_STEPS)
class ProbeInsertEnv(MemoryManipEnv):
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

    **Version.** v0: first version.
    """

    N_SEARCH = D.N_HOLES
    HOME_FINGER_QPOS = D.HOME_FINGER_QPOS
    FAILURE_NAME = "reprobed_hole"
    third_camera_eye = (0.3, -0.35, 0.35)
    third_camera_target = (0.0, 0.0, 0.03)

    def _build_task_scene(self, options: dict) -> None:
        wood = sapien.render.RenderMaterial(base_color=[0.75, 0.62, 0.45, 1])
        dark = sapien.render.RenderMaterial(base_color=[0.12, 0.1, 0.08, 1])
        h, top, hx = D.HOLE_HALF, D.FIXTURE_TOP, D.FIXTURE_HALF_X
        ys = [(k - (D.N_HOLES - 1) / 2) * D.HOLE_PITCH for k in range(D.N_HOLES)]
        y_end = ys[-1] + h + 0.03
        fb = self.scene.create_actor_builder()

        def box(centre, half, mat=wood, collide=True):
            pose = sapien.Pose(p=list(centre))
            if collide:
                fb.add_box_collision(pose=pose, half_size=list(half))
            fb.add_box_visual(pose=pose, half_size=list(half), material=mat)

        # along y: solid blocks at both ends and between the holes
        edges = [-y_end] + [y for k in ys for y in (k - h, k + h)] + [y_end]
        for y0, y1 in zip(edges[0::2], edges[1::2]):
            box((0, (y0 + y1) / 2, top / 2), (hx, (y1 - y0) / 2, top / 2))
        for y in ys:
            for side in (-1, 1):  # in front of and behind each hole
                box((side * (h + hx) / 2, y, top / 2), ((hx - h) / 2, h, top / 2))
            # the same dark floor in every hole (visual only: the plugs below do the stopping)
            box((0, y, D.SHALLOW_FLOOR - 0.001), (h, h, 0.001), dark, collide=False)
        fb.initial_pose = sapien.Pose(p=[D.FIXTURE_X, D.FIXTURE_Y, 0.0])
        self.fixture = fb.build_kinematic(name="fixture")

        self.plugs = []
        for k in range(D.N_HOLES):
            pb = self.scene.create_actor_builder()
            pb.add_box_collision(half_size=[h - 0.0005, h - 0.0005, D.SHALLOW_FLOOR / 2])
            pb.initial_pose = sapien.Pose(p=[D.FIXTURE_X, D.FIXTURE_Y + ys[k], _PARKED_Z - k])
            self.plugs.append(pb.build_kinematic(name=f"plug_{k}"))

        grip = sapien.pysapien.physx.PhysxMaterial(1.5, 1.5, 0.0)
        peg = self.scene.create_actor_builder()
        peg.add_box_collision(half_size=list(D.PEG_HALF), material=grip, density=600)
        peg.add_box_visual(half_size=list(D.PEG_HALF),
                           material=sapien.render.RenderMaterial(base_color=[0.95, 0.5, 0.1, 1]))
        peg.initial_pose = sapien.Pose(p=[*D.PEG_XY, D.PEG_HALF[2]])
        self.peg = peg.build(name="peg")

    def definition_sample(self, rng: np.random.Generator, options: dict):
        return D.sample_episode(rng, options)

    def _reset_progress(self) -> None:
        self.status = np.zeros(D.N_HOLES, dtype=np.int64)
        self.reprobed = False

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

    def _after_control_step(self) -> None:
        self.status, reprobed = D.update_status(self.status, self.episode, self.peg_pose()[:3])
        self.reprobed = self.reprobed or reprobed

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector(), "status": self.status.astype(np.float64),
                "reprobed": np.array([float(self.reprobed)])}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = D.ProbeInsertEpisode.from_vector(vecs["episode"])
        self.status = np.round(vecs["status"]).astype(np.int64)
        self.reprobed = bool(vecs["reprobed"][0] > 0.5)

    def peg_pose(self) -> np.ndarray:
        """(7,) world pose of the peg (centre position, quaternion wxyz)."""
        return _np(self.peg.pose.raw_pose)[0]

    def visible_state(self) -> np.ndarray:
        ep = self.episode
        return np.concatenate([self.peg_pose(), [ep.fixture_x, ep.fixture_y]])

    def _evaluate_np(self) -> dict[str, Any]:
        return {"success": D.is_success(self.episode, self.peg_pose()[:3]), "fail": bool(self.reprobed)}

    def expert_plan(self, order: np.ndarray) -> list:
        """The definition's waypoint plan for this episode and search ``order``."""
        return D.expert_plan(self.episode, order)

    def privileged_info(self) -> dict[str, Any]:
        return {"deep": self.episode.deep, "status": self.status.tolist(), "reprobed": self.reprobed}
