"""The Memory-Manip-Bench predicates in the simulator: what ``info`` says along scripted moves.

The predicates themselves are tested simulator-free in ``test_manip_task_rules.py``; here the
ManiSkill tasks report them: a stack that is seated but still held is no success until the hand
lets go, a peg put into a hole it already left is ``reprobed_hole``, a cube off the table is
``cube_off_table``.
"""

from __future__ import annotations

import numpy as np

from needs import need

maniskill_tasks = need("maniskill_tasks", "the Memory-Manip-Bench tasks run on ManiSkill and SAPIEN")
import torch  # noqa: E402
from mani_skill.utils.structs.pose import Pose  # noqa: E402

from memory_manip import probe_insert as PI  # noqa: E402
from memory_manip import stack_lego as SL  # noqa: E402


def _pose(p):
    p = [float(v) for v in p]
    return Pose.create_from_pq(torch.tensor([p[:3]]), torch.tensor([p[3:]]))


def test_stack_lego_a_seated_block_counts_only_once_released():
    env = maniskill_tasks.make_env("MemoryManip/StackLego-v1", obs_mode="state")
    try:
        env.reset(seed=5)
        expert = maniskill_tasks.make_expert(env)
        expert.reset()
        first = int(expert.order[0])
        obs, info = env.reset(seed=5, options={"good": first})  # the first try stacks
        expert.reset()
        task = env.unwrapped.base_env
        held_seated, released = [], []
        for _ in range(env.max_episode_steps):
            label = expert.current_label
            obs, _, term, trunc, info = env.step(expert.act(obs, info))
            pose = task.block_poses()[first]
            seated = abs(pose[2] - SL.BASE_TOP) < SL.SEATED_TOL
            if seated and task.gripper_width() < SL.RELEASED_WIDTH:
                held_seated.append(info["is_success"])
            if label.startswith("loosen grip"):
                released.append(info["is_success"])
            if term or trunc:
                break
        assert held_seated and not any(held_seated)  # seated in the closed hand: no success yet
        assert info["is_success"] and released[-1] and task.gripper_width() >= SL.RELEASED_WIDTH
    finally:
        env.close()


def test_probe_insert_putting_the_peg_back_into_a_left_hole_is_reprobed_hole():
    env = maniskill_tasks.make_env("MemoryManip/ProbeInsert-v1", obs_mode="state")
    try:
        obs, _ = env.reset(seed=0, options={"deep": 2})
        task = env.unwrapped.base_env
        ep = task.episode
        hold = obs["proprio"]
        xy = PI.hole_xy(ep, 0)
        infos = []
        # into shallow hole 0 (resting on its floor), lifted well out of it, and in again
        for bottom in (PI.SHALLOW_FLOOR + 0.002, PI.LEFT_BOTTOM + 0.05, PI.SHALLOW_FLOOR + 0.002):
            task.peg.set_pose(_pose([*xy, bottom + PI.PEG_HALF[2], 1, 0, 0, 0]))
            task.peg.set_linear_velocity(torch.zeros(1, 3))
            _, _, term, _, info = env.step(hold)
            infos.append((term, info, env.unwrapped.privileged_info()["status"][0]))
        assert [s for _, _, s in infos[:2]] == [PI.PROBED, PI.LEFT]
        assert infos[0][1]["failure"] is None and infos[1][1]["failure"] is None
        term, info, _ = infos[2]
        assert term and info["failure"] == "reprobed_hole" and not info["is_success"]
    finally:
        env.close()


def test_block_swap_a_cube_off_the_table_is_the_failure():
    env = maniskill_tasks.make_env("MemoryManip/BlockSwap-v1", obs_mode="state")
    try:
        obs, _ = env.reset(seed=0)
        task = env.unwrapped.base_env
        _, _, term, _, info = env.step(obs["proprio"])
        assert not term and info["failure"] is None
        task.red.set_pose(_pose([0.0, 2.0, -0.1, 1, 0, 0, 0]))  # beside the table, below its top
        _, _, term, _, info = env.step(obs["proprio"])
        assert term and info["failure"] == "cube_off_table" and not info["is_success"]
    finally:
        env.close()
