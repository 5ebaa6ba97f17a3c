"""Checkpoints written by older code load and act exactly as they did when they were saved."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import camp
from camp.synthetic import cue_image_dataset, cue_observations

FIXTURES = Path(__file__).parent / "fixtures" / "checkpoints_v1"


def _observations(name: str) -> list[dict]:
    if name == "camp_image":
        ep = cue_image_dataset(4, 8, size=24, wrist=True, seed=1)[0]
        return [{k: v[t] for k, v in ep.obs.items()} for t in range(8)]
    return [{"state": o} for o in cue_observations(1, 16)[:16]]


@pytest.mark.parametrize("name,cls", [("camp", "CAMP"), ("dp", "DiffusionPolicy"),
                                      ("camp_image", "CAMP")])
def test_version_1_checkpoint_acts_as_saved(name, cls):
    torch.set_num_threads(1)
    est = camp.CAMP.load(FIXTURES / name, device="cpu")
    assert type(est).__name__ == cls
    expected = np.load(FIXTURES / name / "expected.npz")
    obs = _observations(name)
    state, rollout = None, []
    for o in obs:
        a, state = est.predict(o, state)
        rollout.append(a)
    # equal up to float rounding: CPUs with other vector units sum in another order (1e-6 seen);
    # a weight read under the wrong name or left at its initial value moves actions by O(1)
    np.testing.assert_allclose(np.stack(rollout), expected["rollout"], rtol=0, atol=1e-4)
    pol = est.as_policy()
    pol.reset(seed=5)
    np.testing.assert_allclose(np.stack([pol.act(o) for o in obs]), expected["keyed"], rtol=0,
                               atol=1e-4)
