"""Block-Swap: swap a red and a blue cube through a buffer slot; the initial assignment is random."""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from maniskill_tasks.definitions import block_swap as D


@register_env("MemoryManip/BlockSwap-v0", max_episode_steps=D.MAX_EPISODE_STEPS)
class BlockSwapEnv(MemoryManipEnv):
    """Block-Swap: exchange two cubes' places via a buffer, remembering where each started.

    **Description.** A red and a blue cube stand on two identical grey slot markers (A and B); a
    yellow marker between them is the buffer. The robot swaps the cubes: A -> buffer, B -> A,
    buffer -> B.

    **Observation.** ``state``: both cubes' poses (2 x 7: position, quaternion wxyz) and the three
    markers' xy (6), plus proprioception; ``rgb``: third-person and wrist RGB plus proprioception.

    **Action.** 7-D absolute TCP target in the robot base frame (``pd_ee_pose``).

    **Hidden state.** The initial assignment (``privileged_info()["red_on_a"]``), saved with the
    simulator state under ``get_state_dict()["task"]``.

    **Aliasing.** The initial assignment is random, so the finished swap of an episode that began
    with red on A (now blue on A, red on B, hand at home, gripper open) is exactly the first
    picture of an episode that begins with blue on A. In the first case the expert is done and
    stays home; in the second it starts carrying the cube on A to the buffer. Mid-task, the same
    holds for "one cube in the buffer": which slot it must return to depends on where it came from.

    **Success.** Each cube rests within 2.5 cm (xy) of the other's starting slot and the gripper
    has let go. **Failure** (``"cube_off_table"``): a cube fell off the table.

    **Randomization.** The initial assignment (fair coin), each marker's xy (+-1.5 cm), the robot's
    initial joints (Gaussian, 0.02 rad).

    **Version.** v0: first version.
    """

    FAILURE_NAME = "cube_off_table"
    HOME_FINGER_QPOS = D.HOME_FINGER_QPOS
    third_camera_eye = (0.3, 0.0, 0.32)
    third_camera_target = (-0.05, 0.0, 0.0)

    def _build_task_scene(self, options: dict) -> None:
        self.red = actors.build_cube(self.scene, D.CUBE_HALF, [0.85, 0.1, 0.1, 1], "red_cube",
                                     initial_pose=sapien.Pose(p=[D.ROW_X, D.SLOT_Y[0], D.CUBE_HALF]))
        self.blue = actors.build_cube(self.scene, D.CUBE_HALF, [0.1, 0.25, 0.9, 1], "blue_cube",
                                      initial_pose=sapien.Pose(p=[D.ROW_X, D.SLOT_Y[1], D.CUBE_HALF]))
        self.markers = []
        for i, (name, color) in enumerate((("slot_a", [0.5, 0.5, 0.5, 1]), ("slot_b", [0.5, 0.5, 0.5, 1]),
                                           ("buffer", [0.95, 0.85, 0.2, 1]))):
            m = actors.build_box(self.scene, [D.MARKER_HALF, D.MARKER_HALF, 0.0005], color, name,
                                 body_type="kinematic", add_collision=False,
                                 initial_pose=sapien.Pose(p=[D.ROW_X, [D.SLOT_Y[0], D.SLOT_Y[1], D.BUFFER_Y][i], 0.0005]))
            self.markers.append(m)

    def definition_sample(self, rng: np.random.Generator, options: dict):
        return D.sample_episode(rng, options)

    def _place_task_scene(self) -> None:
        ep = self.episode
        for i, m in enumerate(self.markers):
            m.set_pose(Pose.create_from_pq(torch.tensor([[*ep.slot_xy(i), 0.0005]], dtype=torch.float32)))
        for cube, actor in (("red", self.red), ("blue", self.blue)):
            xy = ep.slot_xy(ep.start_slot(cube))
            actor.set_pose(Pose.create_from_pq(torch.tensor([[*xy, D.CUBE_HALF]], dtype=torch.float32)))
            actor.set_linear_velocity(torch.zeros(1, 3))
            actor.set_angular_velocity(torch.zeros(1, 3))

    def cube_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World poses (position, quaternion wxyz; 7 each) of the red and the blue cube."""
        return _np(self.red.pose.raw_pose)[0], _np(self.blue.pose.raw_pose)[0]

    def visible_state(self) -> np.ndarray:
        red, blue = self.cube_poses()
        return np.concatenate([red, blue, np.asarray(self.episode.slots, dtype=np.float64).reshape(-1)])

    def _evaluate_np(self) -> dict[str, Any]:
        red, blue = self.cube_poses()
        return {"success": D.is_success(red[:3], blue[:3], self.gripper_width(), self.episode),
                "fail": D.is_failure(red[:3], blue[:3])}

    def expert_plan(self, order: np.ndarray) -> list:
        """The definition's waypoint plan for this episode."""
        return D.expert_plan(self.episode, order)

    def privileged_info(self) -> dict[str, Any]:
        return {"red_on_a": self.episode.red_on_a}
