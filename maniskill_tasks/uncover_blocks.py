"""Uncover-Blocks: three identical covers, a block under one; lift each once until the block shows up."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from memory_manip import uncover_blocks as D


@register_env("MemoryManip/UncoverBlocks-v1", max_episode_steps=D.MAX_EPISODE_STEPS)
class UncoverBlocksEnv(D.UncoverBlocksRules, MemoryManipEnv):
    """Uncover-Blocks: find the red block under one of three identical upturned cups.

    **Description.** Three identical grey covers (upturned square cups, open at the bottom, with a
    knob on top) stand in a row on the table; a red cube hides under one of them. The robot lifts
    a cover by its knob to look under it and, when it is empty, puts it back on its spot.

    **Observation.** ``state``: the covers' poses (3 x 7: position of the rim centre, quaternion
    wxyz), the block's position (3, zeros while it is covered) and a visibility flag (1), plus
    proprioception; ``rgb``: third-person and wrist RGB plus proprioception.

    **Action.** 7-D absolute TCP target in the robot base frame (``pd_ee_pose``).

    **Hidden state.** Which cover hides the block, and which covers were already lifted and put
    back (task progress); both saved with the simulator state under ``get_state_dict()["task"]``.

    **Aliasing.** An empty cover that was lifted and put back looks like one never touched. After
    the expert has looked under one cover and returned home, the scene and the robot look as they
    did at the start (to within the few millimetres the put-back moves the cover); at the start any
    cover is a fine next choice, now the one already lifted is not. Only memory of the lift tells
    the two apart.

    **Success.** No cover stands over the block any more (its cover lifted at least ~2.5 cm above
    the block's top or moved off it): the block is visible. **Failure** (``"relifted_empty_cover"``):
    a cover found empty and put back is lifted again (rim >= 5 cm).

    **Randomization.** The block's cover (uniform over 3), the row's x and y (+-2 cm), the robot's
    initial joints (Gaussian, 0.02 rad).

    **Version.** v1: a 4 cm block (v0: 3 cm, a sliver in the third view); third camera low in
    front of the row, looking under a lifted cover (v0 looked down from above, and the wrist
    camera never sees under the cover it holds).
    """

    def _build_task_scene(self, options: dict) -> None:
        grey = sapien.render.RenderMaterial(base_color=[0.6, 0.62, 0.66, 1])
        dark = sapien.render.RenderMaterial(base_color=[0.2, 0.2, 0.22, 1])
        self.covers = []
        for k in range(D.N_COVERS):
            b = self.scene.create_actor_builder()
            # actor frame at the rim's centre, so the pose's z is the height the cover is lifted
            for centre, half, knob in D.cover_parts():
                pose = sapien.Pose(p=list(centre))
                b.add_box_collision(pose=pose, half_size=list(half), density=500)
                b.add_box_visual(pose=pose, half_size=list(half), material=dark if knob else grey)
            b.initial_pose = sapien.Pose(p=[D.ROW_X, (k - 1) * D.PITCH, 0.0])
            self.covers.append(b.build(name=f"cover_{k}"))
        self.block = actors.build_cube(self.scene, D.BLOCK_HALF, [0.85, 0.1, 0.1, 1], "block",
                                       initial_pose=sapien.Pose(p=[D.ROW_X, 0.0, D.BLOCK_HALF]))

    def _place_task_scene(self) -> None:
        ep = self.episode
        for k, cover in enumerate(self.covers):
            cover.set_pose(Pose.create_from_pq(torch.tensor([[*D.cover_xy(ep, k), 0.0]], dtype=torch.float32)))
            cover.set_linear_velocity(torch.zeros(1, 3))
            cover.set_angular_velocity(torch.zeros(1, 3))
        self.block.set_pose(Pose.create_from_pq(torch.tensor(D.block_position(ep)[None], dtype=torch.float32)))
        self.block.set_linear_velocity(torch.zeros(1, 3))
        self.block.set_angular_velocity(torch.zeros(1, 3))

    def cover_poses(self) -> np.ndarray:
        """(3, 7) world poses of the covers (rim centre position, quaternion wxyz)."""
        return np.stack([_np(c.pose.raw_pose)[0] for c in self.covers])

    def block_position(self) -> np.ndarray:
        """World position of the block's centre."""
        return _np(self.block.pose.p)[0]
