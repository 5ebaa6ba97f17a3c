"""scripts/findsoda_choices.py: the drawer sequence of a Find-Soda episode and the count of right
second and third choices that docs/results/memory_manip/README.md quotes."""

from __future__ import annotations

import json
from pathlib import Path

from project_scripts import load_script

ROOT = Path(__file__).resolve().parents[1]


def test_choices_count_each_decision_once():
    fc = load_script("findsoda_choices")
    eps = [
        {"soda": 0, "order": [0], "outcome": "success"},           # no second choice needed
        {"soda": 1, "order": [0, 1], "outcome": "success"},        # second choice right
        {"soda": 2, "order": [0, 1, 2], "outcome": "success"},     # second wrong, third right
        {"soda": 2, "order": [1, 0, 1], "outcome": "reopened_empty_drawer"},  # third wrong
        {"soda": 2, "order": [1, 1], "outcome": "reopened_empty_drawer"},     # re-opened at once
        {"soda": 1, "order": [0], "outcome": "time-out"},          # never chose again
    ]
    c = fc.choices(eps)
    assert (c["needed_2"], c["right_2"], c["reopened_at_2"]) == (5, 1, 1)
    assert (c["needed_3"], c["right_3"]) == (2, 1)
    assert c["first_drawer"] == {0: 4, 1: 2}
    assert c["outcomes"] == {"success": 3, "reopened_empty_drawer": 2, "time-out": 1}


def test_a_shipped_policy_s_first_episode_matches_its_committed_evaluation():
    import torch

    fc = load_script("findsoda_choices")
    folder = ROOT / "models" / "memory_manip" / "FindSoda-v1" / "ptp"
    committed = json.loads((ROOT / "docs" / "results" / "memory_manip" / "evals" /
                            "MemoryManip_FindSoda-v1__ptp__320__s0.json").read_text())["episodes"][0]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rec = fc.record(str(folder), episodes=1, demos=[])
    finally:
        torch.set_num_threads(threads)
    (ep,) = rec["own"]
    assert ep["seed"] == committed["seed"]
    assert (ep["outcome"] == "success") == committed["success"]
    # a success ends with the soda's drawer pulled out, each drawer opened at most once
    assert ep["order"] and ep["order"][-1] == ep["soda"]
    assert len(set(ep["order"])) == len(ep["order"])
    assert len(ep["order"]) == committed["progress"]["drawers_opened_max"]
