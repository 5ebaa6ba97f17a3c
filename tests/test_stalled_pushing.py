"""scripts/stalled_pushing.py: which failed Memory-T episodes end with the block at rest, the
count docs/results/memory_t_cpu/README.md quotes for ACT."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from project_scripts import load_script

ROOT = Path(__file__).resolve().parents[1]


def test_at_rest_looks_at_the_blocks_over_the_last_window_only():
    sp = load_script("stalled_pushing")
    t = np.zeros((300, 4))
    t[:, 0] = np.sin(np.arange(300)) * 10          # the pusher dithers
    t[:150, 2] = np.arange(150) * 3.0              # the block moved 3 px a step, then stopped
    t[150:, 2] = 149 * 3.0
    assert sp.at_rest(t, window=150)
    assert not sp.at_rest(t, window=152)            # reaches back to its last move (step 148)
    t[-1, 3] += 2.5                                 # a nudge at the very end
    assert not sp.at_rest(t, window=150)
    assert 19 < sp.pusher_range(t) <= 20


def test_a_shipped_policy_s_first_episode_matches_its_committed_evaluation():
    import torch

    sp = load_script("stalled_pushing")
    committed = json.loads((ROOT / "docs" / "results" / "memory_t_cpu" / "evals" /
                            "MemoryT_FindTrack-v1__dp__320__s0.json").read_text())["episodes"][0]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rec = sp.record(str(ROOT / "models" / "memory_t" / "FindTrack-v1" / "dp"),
                        "MemoryT/FindTrack-v1", episodes=1)
    finally:
        torch.set_num_threads(threads)
    (ep,) = rec["episodes"]
    assert ep["seed"] == committed["seed"] and ep["steps"] == committed["steps"]
    assert (ep["outcome"] == "success") == committed["success"]
    np.testing.assert_allclose(ep["final_block_poses"],
                               committed["progress"]["final_block_poses"], atol=1e-3)
    assert sp.summarize(rec)["episodes"] == 1
