"""Push-T against the reference (gym-pusht) fixture made by scripts/make_pusht_reference.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import pusht_tasks

FIXTURE = Path(__file__).parent / "fixtures" / "pusht_reference.npz"


@pytest.fixture(scope="module")
def ref():
    d = np.load(FIXTURE)
    return {k: d[k] for k in d.files}


def _replay(ref, k):
    env = pusht_tasks.make_env("MemoryT/PushT-v0").unwrapped
    rs = ref["reset_states"][k]
    opts = None if np.isnan(rs).all() else {"reset_to_state": rs}
    obs, _ = env.reset(seed=int(ref["seeds"][k]), options=opts)
    states, covs = [obs], []
    for a in ref["actions"][k]:
        obs, _, _, _, info = env.step(a)
        states.append(obs)
        covs.append(info["coverage"])
    return np.array(states), np.array(covs)


def test_fixture_is_small_and_from_the_reference(ref):
    assert FIXTURE.stat().st_size < 1_000_000
    meta = json.loads(str(ref["meta"]))
    assert meta["pymunk"].startswith("6.") and "gym-pusht" in meta["source"]
    # contact-rich: the block really moves in (nearly) every case
    moved = np.linalg.norm(ref["states"][:, -1, 2:4] - ref["states"][:, 0, 2:4], axis=1)
    assert np.mean(moved > 20.0) >= 0.9


def test_matches_reference(ref):
    n = len(ref["seeds"])
    close = 0
    for k in range(n):
        states, covs = _replay(ref, k)
        # exact for the first 10 steps (initial state from the seed / reset_to_state included)
        assert np.array_equal(states[:11], ref["states"][k, :11]), f"case {k} differs early"
        err = np.abs(states[-1, 2:4] - ref["states"][k, -1, 2:4]).max()
        close += err <= 1.0
        np.testing.assert_allclose(covs, ref["coverage"][k], atol=1e-9)
    assert close / n >= 0.9
