"""Demonstrations collected on several processes are the file one process writes: the same
episodes in the same seed order, the same expert tally, a failed attempt skipped alike."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner

from camp.data import load_dataset, read_meta
from camp.evaluation.demos import collect_demonstrations, state_difference
from cli.main import cli

TASK = "MemoryT/MultiGoals-v0"
# the expert needs about 120 steps here: with 119, seed 0 times out and seeds 1, 2 succeed
SHORT = {"max_episode_steps": 119}


def test_parallel_collection_writes_the_serial_file(tmp_path):
    serial = collect_demonstrations(TASK, 2, 0, tmp_path / "serial.h5", obs_mode="keypoints",
                                    env_kwargs=SHORT, max_attempts=8, progress=False)
    assert serial.kept_seeds == [1, 2] and serial.attempts == 3  # the planted failure is there
    res = CliRunner().invoke(cli, ["collect", "--task", TASK, "--episodes", "2", "--seed", "0",
                                   "--obs-mode", "keypoints", "--max-steps", "119",
                                   "--max-attempts", "8", "--workers", "2", "--quiet",
                                   "--out", str(tmp_path / "parallel.h5")])
    assert res.exit_code == 0, res.output
    assert "wrote 2 episodes" in res.output and "2/3 successful attempts" in res.output
    a = load_dataset(tmp_path / "serial.h5", load_env_states=True)
    b = load_dataset(tmp_path / "parallel.h5", load_env_states=True)
    assert [ep.seed for ep in a] == [ep.seed for ep in b] == [1, 2]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.actions, y.actions)
        assert state_difference(x.obs, y.obs) == 0.0
        assert state_difference(x.env_states, y.env_states) == 0.0
    assert read_meta(tmp_path / "serial.h5")["expert"] == read_meta(tmp_path / "parallel.h5")["expert"]
