"""Block-Swap: swap a red and a blue cube through a buffer slot; the initial assignment is random."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from memory_manip import block_swap as D


@register_env("MemoryManip/BlockSwap-v1", max_episode_steps=D.MAX_EPISODE_STEPS)
class BlockSwapEnv(D.BlockSwapRules, MemoryManipEnv):
    """Block-Swap: exchange two cubes' places via a buffer, remembering where each started.

    **Description.** A red and a blue cube stand on the table at two places, A (towards -y) and B
    (towards +y), that nothing marks; a yellow marker between them is the buffer. The robot swaps
    the cubes: A -> buffer, B -> A, buffer -> B.

    **Observation.** ``state``: both cubes' poses (2 x 7: position, quaternion wxyz) and the buffer
    marker's xy (2), plus proprioception; ``rgb``: third-person and wrist RGB plus proprioception.
    Places A and B are not in the observation: they are seen only while a cube stands on them.

    **Action.** 7-D absolute TCP target in the robot base frame (``pd_ee_pose``).

    **Hidden state.** Once a cube has left it, where A (then B) was: the episode's places
    (``episode.slots``) and the initial assignment (``privileged_info()["red_on_a"]``), saved with
    the simulator state under ``get_state_dict()["task"]``.

    **Aliasing.** Mid-task: with the first cube in the buffer and the hand rising from it, the
    observation is the same wherever in its region A was (no marker, no trace; the hiding test
    puts the same scene into episodes with A elsewhere and compares every observation and camera
    image), but the cube on B must go exactly there (within 2.5 cm; A is drawn from an 8 x 7 cm
    region). At the end: the initial assignment is random, so the finished swap of an episode that
    began with red on A (now blue on A, red on B, hand at home, gripper open) is exactly the first
    picture of an episode that begins with blue on A; in the first case the expert is done and
    stays home, in the second it starts carrying the cube on A to the buffer.

    **Success.** Each cube rests within 2.5 cm (xy) of the other's starting place and the gripper
    has let go. **Failure** (``"cube_off_table"``): a cube fell off the table.

    **Randomization.** The initial assignment (fair coin); A and B uniform in 8 x 7 cm regions
    centred at y = -+14 cm; the buffer marker's xy (+-1.5 cm); the robot's initial joints
    (Gaussian, 0.02 rad).

    **Version.** v1: A and B are unmarked (v0 had grey slot markers, so mid-task the empty marker
    showed where the next cube goes) and drawn from regions several times the placing tolerance
    (v0: +-1.5 cm jitter); the state observation holds only the buffer's xy (v0: all three
    markers'); third camera in front of the row.
    """

    def _build_task_scene(self, options: dict) -> None:
        self.red = actors.build_cube(self.scene, D.CUBE_HALF, [0.85, 0.1, 0.1, 1], "red_cube",
                                     initial_pose=sapien.Pose(p=[D.ROW_X, D.SLOT_Y[0], D.CUBE_HALF]))
        self.blue = actors.build_cube(self.scene, D.CUBE_HALF, [0.1, 0.25, 0.9, 1], "blue_cube",
                                      initial_pose=sapien.Pose(p=[D.ROW_X, D.SLOT_Y[1], D.CUBE_HALF]))
        self.buffer_marker = actors.build_box(self.scene, [D.MARKER_HALF, D.MARKER_HALF, 0.0005],
                                              [0.95, 0.85, 0.2, 1], "buffer", body_type="kinematic",
                                              add_collision=False,
                                              initial_pose=sapien.Pose(p=[D.ROW_X, D.BUFFER_Y, 0.0005]))

    def _place_task_scene(self) -> None:
        ep = self.episode
        self.buffer_marker.set_pose(Pose.create_from_pq(torch.tensor([[*ep.slot_xy(2), 0.0005]], dtype=torch.float32)))
        for cube, actor in (("red", self.red), ("blue", self.blue)):
            xy = ep.slot_xy(ep.start_slot(cube))
            actor.set_pose(Pose.create_from_pq(torch.tensor([[*xy, D.CUBE_HALF]], dtype=torch.float32)))
            actor.set_linear_velocity(torch.zeros(1, 3))
            actor.set_angular_velocity(torch.zeros(1, 3))

    def cube_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World poses (position, quaternion wxyz; 7 each) of the red and the blue cube."""
        return _np(self.red.pose.raw_pose)[0], _np(self.blue.pose.raw_pose)[0]
