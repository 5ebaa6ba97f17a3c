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
    """Every case, every step, bit for bit: the replica delivers that on the pinned pymunk, so the
    test demands it (an ulp of drift in the dynamics or the reset shows here)."""
    n, steps = ref["actions"].shape[:2]
    assert (n, steps) == (40, 60)
    for k in range(n):
        states, covs = _replay(ref, k)
        diff = np.nonzero(np.any(states != ref["states"][k], axis=1))[0]
        assert diff.size == 0, f"case {k} (seed {int(ref['seeds'][k])}) first differs at step {diff[0]}"
        # coverage is computed by our polygon clipping, the reference's by shapely: same to 1e-9
        np.testing.assert_allclose(covs, ref["coverage"][k], rtol=0, atol=1e-9, err_msg=f"case {k}")
