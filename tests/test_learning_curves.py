"""Learning curves: snapshots during a fit (without changing it) and their evaluation."""

from __future__ import annotations

import json
import shutil

import numpy as np
import torch
from click.testing import CliRunner

import camp
from camp.base import load
from camp.evaluation.curves import evaluate_snapshots, pooled, snapshot_folders, write_curves
from camp.evaluation.demos import collect_demonstrations
from cli.main import cli


def _fit(cls, demos, run_dir, **kw):
    return cls(preset="smoke", seed=0, verbose=False, warmup_steps=12, finetune_steps=12,
               **({"pretrain_steps": 6} if cls is camp.CAMP else {})).fit(
        str(demos), run_dir=run_dir, **kw)


def test_snapshots_do_not_change_the_fit_and_the_last_is_the_final_policy(tmp_path):
    demos = tmp_path / "d.h5"
    collect_demonstrations("MemoryT/PushT-v0", 3, 0, demos, obs_mode="keypoints", progress=False)
    for cls in (camp.DiffusionPolicy, camp.CAMP):
        plain = _fit(cls, demos, tmp_path / f"{cls.__name__}_plain")
        snapped = _fit(cls, demos, tmp_path / f"{cls.__name__}_snap", snapshot_every=8)
        a, b = plain.model_.state_dict(), snapped.model_.state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a), cls.__name__
        folders = snapshot_folders(tmp_path / f"{cls.__name__}_snap")
        assert [f.name for f in folders] == ["step_0000008", "step_0000016", "step_0000024"]
        info = [json.loads((f / "snapshot.json").read_text()) for f in folders]
        assert [i["step"] for i in info] == [8, 16, 24]
        assert info[0]["cpu_s"] <= info[1]["cpu_s"] <= info[2]["cpu_s"]
        last = load(folders[-1]).model_.state_dict()
        assert all(torch.equal(last[k], b[k]) for k in b)
        # an earlier snapshot holds other (earlier EMA) weights
        first = load(folders[0]).model_.state_dict()
        assert not all(torch.equal(first[k], b[k]) for k in b)


def test_a_snapshot_every_step_keeps_one_per_step(tmp_path):
    """``snapshot_every=1`` is the finest curve, not "no snapshots"."""
    demos = tmp_path / "d.h5"
    collect_demonstrations("MemoryT/PushT-v0", 2, 0, demos, obs_mode="keypoints", progress=False)
    run = tmp_path / "run"
    camp.DiffusionPolicy(preset="smoke", seed=0, verbose=False, warmup_steps=2,
                         finetune_steps=1).fit(str(demos), run_dir=run, snapshot_every=1)
    assert [f.name for f in snapshot_folders(run)] == ["step_0000001", "step_0000002",
                                                       "step_0000003"]


def test_curve_evaluates_each_snapshot_once_and_plots(tmp_path):
    demos = tmp_path / "d.h5"
    collect_demonstrations("MemoryT/PushT-v0", 2, 0, demos, obs_mode="keypoints", progress=False)
    run = tmp_path / "run"
    _fit(camp.DiffusionPolicy, demos, run, snapshot_every=12)
    pts = evaluate_snapshots(run, "MemoryT/PushT-v0", episodes=2, progress=False)
    assert [p["step"] for p in pts] == [12, 24]
    assert all(p["n_episodes"] == 2 and 0.0 <= p["progress"]["coverage_max"] <= 1.0 for p in pts)
    cached = json.loads((snapshot_folders(run)[0] / "eval.json").read_text())
    assert cached["curve_settings"] == {"task": "MemoryT/PushT-v0", "episodes": 2, "seed": 0}
    mtime = (snapshot_folders(run)[0] / "eval.json").stat().st_mtime_ns
    assert evaluate_snapshots(run, "MemoryT/PushT-v0", episodes=2, progress=False) == pts
    assert (snapshot_folders(run)[0] / "eval.json").stat().st_mtime_ns == mtime  # not redone
    both = pooled([pts, pts])
    assert [p["n_episodes"] for p in both] == [4, 4]
    assert both[0]["success_rate"] == pts[0]["success_rate"]
    paths = write_curves({"dp": pts, "pooled": both}, tmp_path / "curve", "Push-T")
    assert paths["png"].stat().st_size > 1000 and "| 12 |" in paths["md"].read_text()
    # the CLI: the same points, a table and a plot
    res = CliRunner().invoke(cli, ["curve", "--task", "MemoryT/PushT-v0", "--run", f"dp={run}",
                                   "--episodes", "2", "--quiet", "--out", str(tmp_path / "c2")])
    assert res.exit_code == 0, res.output
    saved = json.loads((tmp_path / "c2.json").read_text())
    assert saved["runs"]["dp"] == json.loads(json.dumps(pts))
    # two runs under one name are one recipe's training seeds: kept apart and pooled
    shutil.copytree(run, tmp_path / "run_s1")
    res = CliRunner().invoke(cli, ["curve", "--task", "MemoryT/PushT-v0", "--run", f"dp={run}",
                                   "--run", f"dp={tmp_path / 'run_s1'}", "--episodes", "2",
                                   "--quiet", "--out", str(tmp_path / "c3")])
    assert res.exit_code == 0, res.output
    saved = json.loads((tmp_path / "c3.json").read_text())["runs"]
    assert sorted(saved) == ["dp (run)", "dp (run_s1)", "dp, 2 runs pooled"]
    assert [p["n_episodes"] for p in saved["dp, 2 runs pooled"]] == [4, 4]


def test_curve_names_the_fix_for_a_run_without_snapshots(tmp_path):
    res = CliRunner().invoke(cli, ["curve", "--task", "MemoryT/PushT-v0", "--run", str(tmp_path),
                                   "--out", str(tmp_path / "c")])
    assert res.exit_code != 0 and "--snapshot-every" in res.output


def test_exported_policy_acts_the_same_and_is_smaller(tmp_path):
    demos = tmp_path / "d.h5"
    collect_demonstrations("MemoryT/PushT-v0", 2, 0, demos, obs_mode="keypoints", progress=False)
    run = tmp_path / "run"
    est = _fit(camp.DiffusionPolicy, demos, run)
    res = CliRunner().invoke(cli, ["export", "--policy", str(run), "--out", str(tmp_path / "ship")])
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "ship" / "model_raw.safetensors").exists()
    shipped = load(tmp_path / "ship")
    obs = np.linspace(0, 500, 18)
    a, _ = est.predict(obs, episode_start=[True])
    b, _ = shipped.predict(obs, episode_start=[True])
    np.testing.assert_array_equal(a, b)
    # the summary (what `camp-cli probe` reports of a CAMP's training) ships; the per-step log not
    assert est.history_["metrics"]
    est.history_["summary"] = {"rec_loss_before_finetune": 1.25}
    shipped = load(est.save(tmp_path / "ship2", inference_only=True))
    assert shipped.history_ == {"metrics": [], "summary": {"rec_loss_before_finetune": 1.25}}
