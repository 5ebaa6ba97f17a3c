"""The Multi-Goals diagnostic scripts (``scripts/``) on the real simulator and a tiny policy.

They are analysis tools, not part of the package, but their findings are quoted in the results,
so their plumbing must hold: the handover point, the teacher-forced memory, the depth of the
expert's pushes and the probe's read-out.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from camp import CAMP, envs
from camp.data import load_dataset
from camp.evaluation.demos import collect_demonstrations

ROOT = Path(__file__).resolve().parents[1]
TASK = "MemoryT/MultiGoals-v0"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def demos_and_model(tmp_path_factory):
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("diag")
    demos = tmp / "mg.h5"
    collect_demonstrations(TASK, 4, 0, demos, obs_mode="keypoints", progress=False)
    model = CAMP(preset="smoke", seed=0, verbose=False).fit(str(demos)).save(tmp / "camp")
    return demos, model


def test_handover_point_and_teacher_forced_state(demos_and_model):
    demos, model = demos_and_model
    handover = _script("memory_handover")
    est = CAMP.load(model)
    env = envs.make_env(TASK, obs_mode="keypoints")
    ep = load_dataset(demos)[0]
    t_done = handover.handover_step(env, ep, "done")
    t_left = handover.handover_step(env, ep, "left")
    assert t_done is not None and t_left is not None and t_done <= t_left < len(ep.actions)
    env.reset(seed=ep.seed)
    for a in ep.actions[:t_done]:
        env.step(a)
    assert int(env.unwrapped.privileged_info()["done"].sum()) == 2
    env.close()
    # the state holds the expert's prefix in memory and plans afresh
    state = handover.teacher_forced_state(est, ep, t_done, seed=ep.seed)
    assert state["t"][0] == t_done and state["queue_len"][0] == 0
    assert state["noise_key"][0] == ep.seed
    assert np.abs(state["h"]).sum() > 0


def test_demo_depths_are_inside_the_regions(demos_and_model):
    """The settling expert leaves every region it finished well inside the 30 px line."""
    demos, _ = demos_and_model
    depth = _script("multigoals_depth")
    d = depth.demo_depths(str(demos), 4)
    assert len(d) == 8  # two regions left behind per episode
    assert np.all(d < depth.DONE_RADIUS) and np.median(d) < 15


def test_probe_decision_windows_and_code_lookup():
    probe = _script("probe_memory")
    # one episode whose first flag turns on at t=2 and second at t=4; another with none
    y = np.array([[0, 0]] * 2 + [[1, 0]] * 2 + [[1, 1]] * 2 + [[0, 0]] * 3, float)
    ep_id = np.array([0] * 6 + [1] * 3)
    assert probe.decision_windows(y, ep_id).tolist() == [False, False] + [True] * 4 + [False] * 3
    # code 0 always means flags (1, 0); code 1 is never seen in training: base rate (0, 0)
    codes = np.array([0, 0, 2, 2, 0, 1])
    y = np.array([[1, 0], [1, 0], [0, 0], [0, 0], [1, 0], [1, 1]], float)
    train = np.array([True, True, True, True, False, False])
    assert probe.code_lookup(codes, y, train).tolist() == [[True, False], [False, False]]


def test_scripts_run_end_to_end(demos_and_model):
    demos, model = demos_and_model
    runs = {
        "memory_handover": ["--model", str(model), "--episodes", "2", "--budget", "20"],
        "multigoals_depth": ["--demos", str(demos), "--demo-episodes", "2", "--model",
                             str(model), "--episodes", "1", "--max-steps", "30"],
        "probe_memory": ["--model", str(model), "--demos", str(demos), "--hidden", "10:13"],
    }
    expect = {"memory_handover": "handovers", "multigoals_depth": "policy (1 episodes)",
              "probe_memory": "held-out accuracy"}
    for name, args in runs.items():
        out = subprocess.run([sys.executable, str(ROOT / "scripts" / f"{name}.py"), *args],
                             capture_output=True, text=True, cwd=ROOT, timeout=300,
                             env={**os.environ, "OMP_NUM_THREADS": "1"})
        assert out.returncode == 0, f"{name}: {out.stderr[-2000:]}"
        assert expect[name] in out.stdout, f"{name}: {out.stdout}"
