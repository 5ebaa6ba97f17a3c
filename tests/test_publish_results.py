"""scripts/publish_results.py: the outcomes table that the results READMEs quote."""

from __future__ import annotations

import json
from pathlib import Path

from project_scripts import load_script


def _eval(path: Path, episodes: list[dict]) -> Path:
    path.write_text(json.dumps({"episodes": episodes, "mean_steps": 100.0,
                                "n_success": sum(e["success"] for e in episodes)}))
    return path


def test_outcomes_count_failure_modes_and_memory_errors_inside_time_outs(tmp_path):
    pr = load_script("publish_results")
    ok = {"success": True, "failure": None, "progress": {"locked_rehooks_max": 0.0}}
    rehooked = {"success": False, "failure": None, "progress": {"locked_rehooks_max": 2.0}}
    plain = {"success": False, "failure": None, "progress": {"locked_rehooks_max": 0.0}}
    door = _eval(tmp_path / "door.json", [ok, rehooked, rehooked, plain])
    drawer = _eval(tmp_path / "soda.json", [
        {"success": True, "failure": None, "progress": {}},
        {"success": False, "failure": "reopened_empty_drawer", "progress": {}},
        {"success": False, "failure": None, "progress": {}}])
    lines = pr.outcome_table([door, drawer]).splitlines()
    assert lines[0] == ("| model | success | time-outs | `reopened_empty_drawer` | "
                        "`rehooked_locked_handle` (in time-outs) | mean steps |")
    # 3 time-outs, 2 of which re-entered a locked handle; Find-Soda does not measure it
    assert lines[2] == "| door | 1/4 | 3 | 0 | 2 | 100 |"
    assert lines[3] == "| soda | 1/3 | 1 | 1 | - | 100 |"
