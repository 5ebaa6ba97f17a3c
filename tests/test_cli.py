"""camp-cli end to end on real simulators: collect -> replay (exact) -> train -> eval."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from camp.data import load_dataset, read_meta
from cli.main import cli

TASK = "MemoryT/MultiGoals-v0"


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "multigoals.h5"
    res = CliRunner().invoke(cli, ["collect", "--task", TASK, "--episodes", "2", "--seed", "3",
                                   "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    return out


def test_collect_writes_the_dataset_format(demos):
    meta = read_meta(demos)
    assert meta["env_info"]["env_id"] == TASK
    assert meta["expert"]["successes"] == 2 and meta["expert"]["attempts"] >= 2
    seeds = [e["episode_seed"] for e in meta["episodes"]]
    assert len(seeds) == 2 and all(s >= 3 for s in seeds) and len(set(seeds)) == 2
    ds = load_dataset(demos, load_env_states=True)
    ep = ds[0]
    assert ep.success and ep.actions.shape[1] == 2
    assert ep.obs["state"].shape[0] == ep.length + 1 == ep.env_states.shape[0]


def test_replay_is_exact_and_writes_a_video(demos, tmp_path):
    video = tmp_path / "ep1.mp4"
    res = CliRunner().invoke(cli, ["replay", "--demos", str(demos), "--episode", "1",
                                   "--video", str(video)])
    assert res.exit_code == 0, res.output
    assert "replay exact" in res.output and "success True" in res.output
    assert video.stat().st_size > 1000
    import imageio.v2 as imageio

    frames = imageio.mimread(video, memtest=False)
    assert len(frames) == load_dataset(demos)[1].length + 1


def test_replay_detects_a_tampered_recording(demos, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(demos.read_bytes())
    bad.with_suffix(".json").write_text(demos.with_suffix(".json").read_text())
    with h5py.File(bad, "a") as f:
        f["traj_0/actions"][5] = f["traj_0/actions"][5] + np.float32(40.0)
    res = CliRunner().invoke(cli, ["replay", "--demos", str(bad), "--episode", "0"])
    assert res.exit_code == 1
    assert "DIVERGED at step 6" in res.output


def test_collect_rejects_an_unknown_task(tmp_path):
    res = CliRunner().invoke(cli, ["collect", "--task", "MemoryT/Nope-v0", "--episodes", "1",
                                   "--out", str(tmp_path / "x.h5")])
    assert res.exit_code != 0 and "unknown task id" in res.output


def test_train_and_eval_a_smoke_policy(demos, tmp_path):
    runner = CliRunner()
    model = tmp_path / "model"
    res = runner.invoke(cli, ["train", "--task", TASK, "--demos", str(demos), "--method", "camp",
                              "--preset", "smoke", "--out", str(model)])
    assert res.exit_code == 0, res.output
    (run,) = model.iterdir()  # one run folder, {task}__{method}__{seed}__{time}
    assert (run / "checkpoint" / "meta.json").exists()
    out = tmp_path / "results.json"
    res = runner.invoke(cli, ["eval", "--task", TASK, "--policy", str(run), "--episodes", "2",
                              "--seed", "0", "--out", str(out), "--demos", str(demos), "--quiet"])
    assert res.exit_code == 0, res.output
    r = json.loads(out.read_text())
    assert r["success_rate"] == sum(e["success"] for e in r["episodes"]) / 2 == r["n_success"] / 2
    assert f"success {100 * r['success_rate']:.1f}%" in res.output
    assert [e["seed"] for e in r["episodes"]] == [1_000_000, 1_000_001]
    assert all(e["steps"] > 0 for e in r["episodes"])


def test_eval_defaults_to_the_policys_observation_mode(tmp_path):
    """A policy trained on keypoints is evaluated on keypoints without being told."""
    runner = CliRunner()
    demos = tmp_path / "kp.h5"
    res = runner.invoke(cli, ["collect", "--task", TASK, "--episodes", "1", "--obs-mode",
                              "keypoints", "--out", str(demos), "--quiet"])
    assert res.exit_code == 0, res.output
    model = tmp_path / "model"
    res = runner.invoke(cli, ["train", "--task", TASK, "--demos", str(demos), "--method", "dp",
                              "--preset", "smoke", "--out", str(model)])
    assert res.exit_code == 0, res.output
    (run,) = model.iterdir()
    out = tmp_path / "results.json"
    res = runner.invoke(cli, ["eval", "--task", TASK, "--policy", str(run), "--episodes", "1",
                              "--max-steps", "20", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["config"]["obs_mode"] == "keypoints"


def test_bad_input_prints_the_fix_without_a_traceback(demos, tmp_path, monkeypatch):
    args = ["train", "--task", TASK, "--demos", str(demos), "--preset", "smoke", "--quiet",
            "--out", str(tmp_path), "--set", "warmup_steps=0", "--set", "finetune_steps=0"]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 1
    assert "warmup_steps + finetune_steps must be >= 1" in res.output
    assert "CAMP_DEBUG=1" in res.output and "Traceback" not in res.output
    monkeypatch.setenv("CAMP_DEBUG", "1")
    res = CliRunner().invoke(cli, args)
    assert isinstance(res.exception, ValueError)  # the traceback is kept for debugging


def test_bench_table_only_on_an_empty_folder_says_what_to_run(tmp_path):
    res = CliRunner().invoke(cli, ["bench", "--preset", "smoke", "--out", str(tmp_path),
                                   "--task", TASK, "--table-only", "--quiet"])
    assert res.exit_code == 1
    assert "holds no evaluation" in res.output and "without --table-only" in res.output
    assert not list((tmp_path / "demos").iterdir())  # nothing was collected


@pytest.fixture(scope="module")
def dp_run(demos, tmp_path_factory):
    model = tmp_path_factory.mktemp("dp")
    res = CliRunner().invoke(cli, ["train", "--task", TASK, "--demos", str(demos), "--method",
                                   "dp", "--preset", "smoke", "--run-dir", str(model), "--quiet"])
    assert res.exit_code == 0, res.output
    return model


def test_eval_refuses_a_policy_of_another_task(dp_run):
    """The checkpoint records its task: a policy of Multi-Goals is not run on Push-T (the shapes
    match, so it would run) unless asked to."""
    args = ["eval", "--task", "MemoryT/PushT-v0", "--policy", str(dp_run), "--episodes", "1",
            "--max-steps", "3", "--quiet"]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code != 0
    assert "trained on MemoryT/MultiGoals-v0" in res.output and "--allow-other-task" in res.output
    res = CliRunner().invoke(cli, args + ["--allow-other-task"])
    assert res.exit_code == 0, res.output


def test_eval_refuses_demos_of_another_task(dp_run, demos):
    res = CliRunner().invoke(cli, ["eval", "--task", "MemoryT/PushT-v0", "--policy", str(dp_run),
                                   "--demos", str(demos), "--allow-other-task", "--quiet"])
    assert res.exit_code != 0 and "holds demonstrations of MemoryT/MultiGoals-v0" in res.output


def test_set_with_an_unknown_name_lists_the_valid_ones(demos, tmp_path):
    res = CliRunner().invoke(cli, ["train", "--task", TASK, "--demos", str(demos), "--method",
                                   "dp", "--preset", "smoke", "--out", str(tmp_path), "--set",
                                   "nosuch=1", "--quiet"])
    assert res.exit_code == 1 and "Traceback" not in res.output
    assert "no parameters ['nosuch']" in res.output and "finetune_steps" in res.output
