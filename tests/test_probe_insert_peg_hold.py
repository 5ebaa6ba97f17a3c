"""scripts/probe_insert_peg_hold.py: how a policy holds the peg and whether it gets it into a
hole (the Probe-Insert diagnosis of docs/results/memory_manip/pick_precision/README.md)."""

from __future__ import annotations

import numpy as np
from project_scripts import load_script


def test_tilt_is_the_angle_of_the_long_axis_from_vertical():
    ph = load_script("probe_insert_peg_hold")
    assert ph.tilt_deg(np.array([1.0, 0, 0, 0])) < 1e-6
    half = np.radians(10.0) / 2  # 10 degrees about x, then the same about y
    assert abs(ph.tilt_deg(np.array([np.cos(half), np.sin(half), 0, 0])) - 10.0) < 1e-4
    assert abs(ph.tilt_deg(np.array([np.cos(half), 0, np.sin(half), 0])) - 10.0) < 1e-4
    # about the vertical axis the peg stays upright
    assert ph.tilt_deg(np.array([np.cos(half), 0, 0, np.sin(half)])) < 1e-4


def test_summary_counts_only_what_happened():
    ph = load_script("probe_insert_peg_hold")
    rows = [{"seed": 0, "success": True, "tilt_max_deg": 1.0, "tilt_median_deg": 0.5, "hand_tilt_max_deg": 1.0, "tilt_at_rim_deg": 0.5, "miss_at_rim_cm": 0.2,
             "hole_miss_cm": 0.1, "lowest_below_rim_cm": 6.0, "grip_height_cm": 8.0,
             "grip_offset_cm": 0.1},
            {"seed": 1, "success": False, "tilt_max_deg": 7.0, "tilt_median_deg": 6.0, "hand_tilt_max_deg": 7.0, "tilt_at_rim_deg": None, "miss_at_rim_cm": None,
             "hole_miss_cm": 0.4, "lowest_below_rim_cm": 0.5, "grip_height_cm": 6.0,
             "grip_offset_cm": 0.3},
            {"seed": 2, "success": False, "tilt_max_deg": None, "tilt_median_deg": None, "hand_tilt_max_deg": None, "tilt_at_rim_deg": None, "miss_at_rim_cm": None,
             "hole_miss_cm": None, "lowest_below_rim_cm": None, "grip_height_cm": None,
             "grip_offset_cm": None}]
    s = ph.summarize(rows)
    assert (s["episodes"], s["success"], s["lifted"], s["near_rim"]) == (3, 1, 2, 2)
    assert (s["tilted_over_5deg"], s["entered_a_hole"], s["reached_a_floor"]) == (1, 1, 1)
    assert s["tilt_max_median_deg"] == 4.0 and s["grip_height_median_cm"] == 7.0
    # seed 1 came near the rim but never down over a hole: no tilt at the rim to count
    assert s["came_down_over_a_hole"] == 1
    assert s["tilt_at_rim_median_deg"] == 0.5 and s["miss_at_rim_median_cm"] == 0.2


def test_the_expert_holds_the_peg_upright_and_inserts_it():
    """Real ManiSkill rollouts of the scripted expert: the reference the policies are held to."""
    from camp.evaluation.demos import measure_rollouts

    ph = load_script("probe_insert_peg_hold")
    rows = measure_rollouts(ph.TASK, "expert", range(1_000_000, 1_000_002), ph.peg_hold)
    s = ph.summarize(rows)
    assert s["success"] == 2 and s["lifted"] == 2 and s["tilted_over_5deg"] == 0
    assert s["hand_tilt_max_median_deg"] < 5  # the expert's hand points down as it carries
    assert s["hole_miss_median_cm"] < 0.3  # over the hole's centre, 5.5 mm of clearance
    assert s["tilt_at_rim_median_deg"] < 2 and s["miss_at_rim_median_cm"] < 3.1
    assert all(r["lowest_below_rim_cm"] > 2.0 for r in rows)  # down at least to a floor
    # held between the fingers: over the peg's axis, above its lower end and within its 10 cm
    assert all(r["grip_offset_cm"] < 1.0 and 0 < r["grip_height_cm"] < 10 for r in rows)
