"""Stack-Lego: two blocks that look the same, only one stacks on the base's stud; try until one does."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from maniskill_tasks.base import MemoryManipEnv, _np
from memory_manip import stack_lego as D


@register_env("MemoryManip/StackLego-v1", max_episode_steps=D.MAX_EPISODE_STEPS)
class StackLegoEnv(D.StackLegoRules, MemoryManipEnv):
    """Stack-Lego: find the one of two identical-looking blocks whose bottom stacks on the base.

    **Description.** A grey base block with a round stud on top stands between two green 4 cm
    blocks. One block has a hollow bottom (a 3 x 3 x 1.5 cm cavity) that fits over the stud; the
    other's bottom is solid. The bottoms cannot be seen while a block stands on the table, and
    the blocks' tops and sides are identical. A solid block set on the base rests on the stud's
    crown, 4 mm off its centre of mass, and tips over towards -y once the grip loosens (a
    visible failed stack); a hollow one sits flush and upright.

    **Observation.** ``state``: both blocks' poses (2 x 7: position of the bottom face's centre,
    quaternion wxyz) and the base's xy (2), plus proprioception; ``rgb``: third-person and wrist
    RGB plus proprioception.

    **Action.** 7-D absolute TCP target in the robot base frame (``pd_ee_pose``).

    **Hidden state.** Which block stacks (``privileged_info()["good"]``; the blocks' collision
    shapes differ accordingly, their visuals do not) and which block was already tried and put
    back (task progress); saved with the simulator state under ``get_state_dict()["task"]``.

    **Aliasing.** After the expert has tried one block, seen it tip, put it back on its spot and
    returned home, the scene and robot look as they did at the start (to within the few
    millimetres the put-back moves the block); at the start either block is a fine first try, now
    only the other one is. Only memory of the failed stack tells the two apart.

    **Success.** The stackable block sits on the base (bottom within 4 mm of the base's top,
    centre within 1.2 cm), upright (within 6 degrees), and the fingers have let go of it (opening
    >= 4.8 cm). **Failure** (``"retried_bad_block"``): the block that failed and was put back is
    set on the base again.

    **Randomization.** Which block stacks (fair coin), the row's x and the base's y (+-1.5 cm),
    the robot's initial joints (Gaussian, 0.02 rad).

    **Version.** v1: both blocks stand on the same four wall rims (the solid block's plug stops
    1 mm above its bottom face) and have the same mass and inertia, so the hidden bottom changes
    nothing a camera or the state can see until a block is set on the stud (v0's solid bottom
    settled 7 micrometres elsewhere on the table within 15 steps, and one wrist pixel changed);
    third camera in front of the row, where a tipped block shows its tilt.
    """

    def _build_task_scene(self, options: dict) -> None:
        grey = sapien.render.RenderMaterial(base_color=[0.55, 0.55, 0.6, 1])
        green = [0.15, 0.65, 0.3, 1]
        bb = self.scene.create_actor_builder()
        pose = sapien.Pose(p=[0, 0, D.BASE_HALF[2]])
        bb.add_box_collision(pose=pose, half_size=list(D.BASE_HALF))
        bb.add_box_visual(pose=pose, half_size=list(D.BASE_HALF), material=grey)
        stud = sapien.Pose(p=[0, D.STUD_OFFSET_Y, D.BASE_TOP])
        bb.add_sphere_collision(pose=stud, radius=D.STUD_RADIUS)
        bb.add_sphere_visual(pose=stud, radius=D.STUD_RADIUS, material=grey)
        bb.initial_pose = sapien.Pose(p=[D.ROW_X, 0.0, 0.0])
        self.base = bb.build_kinematic(name="base")
        # the hidden variable decides which block gets the hollow bottom; it is known when the
        # scene is built because the scene is rebuilt at every reset (reconfiguration_freq=1)
        good = self._next_good(options)
        self.blocks = []
        h = D.BLOCK_HALF
        grip = sapien.pysapien.physx.PhysxMaterial(1.0, 1.0, 0.0)
        for k in range(D.N_BLOCKS):
            b = self.scene.create_actor_builder()
            mat = sapien.render.RenderMaterial(base_color=green)
            for centre, half in D.block_collision_boxes(hollow=k == good):
                b.add_box_collision(pose=sapien.Pose(p=list(centre)), half_size=list(half), material=grip, density=400)
            # the same mass and inertia for both, so the hidden bottom changes nothing but the contacts
            b.set_mass_and_inertia(D.BLOCK_MASS, sapien.Pose(p=[0, 0, h]), D.block_inertia())
            # the same visual for both: a plain cube (the cavity faces the table, out of view)
            b.add_box_visual(pose=sapien.Pose(p=[0, 0, h]), half_size=[h, h, h], material=mat)
            b.initial_pose = sapien.Pose(p=[D.ROW_X, D.BLOCK_Y[k], 0.0])
            self.blocks.append(b.build(name=f"block_{k}"))
        self._built_good = good

    def _next_good(self, options: dict) -> int:
        """The hidden variable of the episode this scene is being built for."""
        ep = self.peek_episode(options)
        return 0 if ep is None else ep.good

    def _place_task_scene(self) -> None:
        ep = self.episode
        if ep.good != self._built_good:
            raise RuntimeError("Stack-Lego: the scene was built for another hidden variable; "
                               "keep reconfiguration_freq=1 (the default of Memory-Manip-Bench tasks)")
        self.base.set_pose(Pose.create_from_pq(torch.tensor([[*D.base_xy(ep), 0.0]], dtype=torch.float32)))
        for k, blk in enumerate(self.blocks):
            blk.set_pose(Pose.create_from_pq(torch.tensor([[*D.block_spot(ep, k), 0.0]], dtype=torch.float32)))
            blk.set_linear_velocity(torch.zeros(1, 3))
            blk.set_angular_velocity(torch.zeros(1, 3))

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        episode = D.StackLegoEpisode.from_vector(vecs["episode"])
        if episode.good != self._built_good:
            raise RuntimeError("Stack-Lego: this state's hidden variable needs the other block geometry; reset with "
                               "the recorded episode's seed (and options) before restoring its state, as ManiSkill's "
                               "replay_trajectory does")
        super()._set_task_vectors(vecs)

    def block_poses(self) -> np.ndarray:
        """(2, 7) world poses of the blocks (bottom face centre, quaternion wxyz)."""
        return np.stack([_np(b.pose.raw_pose)[0] for b in self.blocks])
