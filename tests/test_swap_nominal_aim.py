"""scripts/swap_nominal_aim.py: the expert that forgot the slots' jitter aims at the nominal
centres, while the env still judges success at the true places."""

from __future__ import annotations

import numpy as np
import pytest

import pusht_tasks
from project_scripts import load_script
from pusht_tasks.swap_direct import SLOT_CENTERS


@pytest.mark.parametrize("task", ["MemoryT/SwapDirect-v0", "MemoryT/SwapShuffle-v0"])
def test_nominal_aim_replaces_only_what_the_expert_reads(task):
    script = load_script("swap_nominal_aim")
    env = pusht_tasks.make_env(task, obs_mode="keypoints")
    for seed in range(6):
        env.reset(seed=seed)
        u = env.unwrapped
        true_targets = u.targets().copy()
        assignment = u.privileged_info()["assignment"]
        script.aim_at_nominal(env)
        info = u.privileged_info()
        # block i goes to the centre of the slot the other block started in
        other_slot = assignment[::-1]
        np.testing.assert_allclose(info["targets"], np.array(SLOT_CENTERS)[other_slot])
        assert not np.allclose(info["targets"], true_targets)   # the jitter is gone
        cogs = np.array([u.sim.block_cog(k) for k in range(2)])
        np.testing.assert_allclose(info["errors"],
                                   np.linalg.norm(cogs - info["targets"], axis=1))
        np.testing.assert_allclose(u.targets(), true_targets)  # success stays the task's
    env.close()
