"""scripts/scene_sensitivity.py: how far a policy's planned target moves when the scene moves
(the copycat check quoted for Block-Swap in docs/results/memory_manip/README.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from project_scripts import load_script

from camp.data import Episode

ROOT = Path(__file__).resolve().parents[1]


class _Planner:
    """Plans 4 targets at a time, each ``gain * state[0] + proprio[0]``; ``observe`` drops the
    plan, as the estimators' does."""

    def __init__(self, gain: float) -> None:
        self.gain = gain

    def predict(self, obs, state=None, episode_start=None):
        target = np.array([self.gain * obs["state"][0] + obs["proprio"][0], 0.0], np.float32)
        plan = np.stack([target * (i + 1) / 4 for i in range(4)])
        return plan[0], {"queue": plan[None, 1:], "queue_len": np.array([3])}

    def observe(self, obs, action, state=None, episode_start=None):
        return {"queue": np.zeros((1, 3, 2), np.float32), "queue_len": np.array([0])}


def _episodes(n: int = 3, length: int = 10):
    rng = np.random.default_rng(0)
    return [Episode(obs={"state": rng.normal(size=(length + 1, 3)).astype(np.float32),
                         "proprio": rng.normal(size=(length + 1, 2)).astype(np.float32)},
                    actions=rng.normal(size=(length, 2)).astype(np.float32), success=True)
            for _ in range(n)]


def test_sensitivity_reads_the_last_target_of_the_plan():
    ss = load_script("scene_sensitivity")
    eps = _episodes()
    follows = ss.scene_sensitivity(_Planner(1.0), eps, "state", [0], 0, [0, 5, 12])
    assert list(follows) == [0, 5]  # no episode reaches step 12
    for mean, std, n in follows.values():  # the plan's last target moves one for one
        assert abs(mean - 1.0) < 1e-4 and std < 1e-4 and n == 3
    copycat = ss.scene_sensitivity(_Planner(0.0), eps, "state", [0], 0, [5])
    assert abs(copycat[5][0]) < 1e-6
    other = ss.scene_sensitivity(_Planner(1.0), eps, "state", [1, 2], 0, [5])
    assert abs(other[5][0]) < 1e-6  # shifting columns the plan ignores


def test_a_shipped_policy_gives_a_sensitivity_per_step(tmp_path):
    """Through a real estimator's predict/observe and plan queue (the shipped Push-T DP)."""
    from camp.base import load
    from camp.data import load_dataset
    from camp.evaluation.demos import collect_demonstrations

    ss = load_script("scene_sensitivity")
    demos = tmp_path / "pusht.h5"
    collect_demonstrations("MemoryT/PushT-v0", 2, 900_000, demos, obs_mode="keypoints",
                           progress=False)
    est = load(ROOT / "models/memory_t/PushT-v0/dp")
    out = ss.scene_sensitivity(est, load_dataset(demos).episodes, "state", [0, 2, 4, 6, 8, 10,
                               12, 14], 0, [0, 8], delta=5.0)
    assert list(out) == [0, 8] and all(np.isfinite(v[0]) and v[2] == 2 for v in out.values())


def test_the_expert_s_first_grasp_is_on_the_cube_at_a():
    """scripts/block_swap_first_grasp.py on the scripted expert: its grasps follow the cube on A
    one for one (the trained policies' slopes of 0.1-0.3 are the README's evidence)."""
    from camp.evaluation.demos import measure_rollouts

    fg = load_script("block_swap_first_grasp")
    rows = measure_rollouts(fg.TASK, "expert", range(1_000_001, 1_000_004), fg.first_grasps)
    summary = fg.summarize(rows)
    assert summary["grasps"] == 3 and summary["within_1p5cm"] == 3
    assert summary["median_error_cm"] < 0.5
    assert all(abs(s - 1.0) < 0.05 for s in summary["slope_xy"])
    assert all(r["error_cm"] < 0.5 and abs(r["cube_b"][1] - r["cube_a"][1]) > 0.2 for r in rows)
    assert fg.summarize(rows[:1]) == {"grasps": 1, "episodes": 1}
