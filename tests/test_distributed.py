"""Data-parallel training on 2 CPU processes (torchrun, gloo): it completes, rank 0 alone writes,
the processes keep the same weights, and the loss falls as in one process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from camp import distributed
from camp.data import DatasetWriter
from camp.synthetic import cue_dataset
from cli.main import cli

pytestmark = pytest.mark.skipif(not torch.distributed.is_available(),
                                reason="torch.distributed is not built in")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("cue") / "cue.h5"
    with DatasetWriter(path, "Synthetic/Cue-v0", {"length": 16}, 16) as w:
        for i, ep in enumerate(cue_dataset(40, length=16, seed=0)):
            w.add_episode(ep.obs, ep.actions, seed=i)
    return path


def _losses(run: Path) -> list[float]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return [r["train/loss_dp"] for r in rows if "train/loss_dp" in r]


def test_two_process_training_saves_once_and_learns_like_one(demos, tmp_path):
    args = ["train", "--task", "Synthetic/Cue-v0", "--demos", str(demos), "--method", "camp",
            "--preset", "smoke", "--set", "warmup_steps=100", "--set", "finetune_steps=100",
            "--quiet"]
    one, two = tmp_path / "one", tmp_path / "two"
    res = CliRunner().invoke(cli, args + ["--run-dir", str(one)])
    assert res.exit_code == 0, res.output
    res = subprocess.run([sys.executable, "-m", "cli.main", *args, "--run-dir", str(two),
                          "--num-processes", "2"], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "on 2 processes" in res.stdout
    assert sorted(p.name for p in two.iterdir()) == ["checkpoint", "config.json", "metrics.jsonl",
                                                     "pretrained_memory.pt"]
    assert not (two / "train_state.pt").exists()
    l1, l2 = _losses(one), _losses(two)
    assert len(l2) == len(l1)  # one log line per interval: rank 0 alone logs
    assert l2[-1] < 0.3 * l2[0] and l1[-1] < 0.3 * l1[0]  # both learn
    assert 0.5 < np.mean(l2[-5:]) / np.mean(l1[-5:]) < 2.0  # ... about as well
    assert l2 != l1  # and the second process did contribute other samples


def _torchrun_worker(demos: Path, run: Path, out: Path, mode: str) -> list[dict]:
    """Run tests/distributed_worker.py on 2 processes; each rank's record."""
    out.mkdir(exist_ok=True)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2",
           str(ROOT / "tests" / "distributed_worker.py"), str(demos), str(run), str(out), mode]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    return [json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1)]


def test_a_signal_to_one_process_stops_all_at_one_step_and_they_resume_apart(demos, tmp_path):
    """SIGTERM to rank 1 alone (rank 0 never sees it): every process stops after the same step,
    rank 0 saves the state once; the resumed ranks draw other samples from each other and end
    with the same weights."""
    from camp.train_state import FILE_NAME

    run = tmp_path / "run"
    r0, r1 = _torchrun_worker(demos, run, tmp_path / "stop", "stop")
    assert "stopped" in r0 and "stopped" in r1, (r0, r1)  # rank 0 stopped too, not hung
    assert r0["optimizer_steps"] == r1["optimizer_steps"]
    assert (run / FILE_NAME).exists() and not (run / "checkpoint").exists()
    r0, r1 = _torchrun_worker(demos, run, tmp_path / "resume", "resume")
    assert r0["world"] == r1["world"] == 2
    assert r0["raw_weights_sha1"] == r1["raw_weights_sha1"]  # averaged gradients, one model
    assert r0["seed_after_fit"] == r1["seed_after_fit"] == 0  # the stream swap is undone
    # each rank resumes with its own random streams: different batches, different gradients
    assert r0["first_local_grads_sha1"] != r1["first_local_grads_sha1"]
    assert not (run / FILE_NAME).exists() and (run / "checkpoint" / "meta.json").exists()


def test_batches_split_and_streams_derive_per_rank():
    cfg = {"batch_size": 64, "memory_batch_size": 16, "lr": 1e-3}
    assert distributed.split_batches(cfg, 2) == {"batch_size": 32, "memory_batch_size": 8,
                                                 "lr": 1e-3}
    with pytest.raises(ValueError, match="multiple of 3"):
        distributed.split_batches(cfg, 3)
    saved = {"rng": np.random.default_rng(5).bit_generator.state,
             "gen": torch.Generator().manual_seed(5).get_state(), "step": 7}
    assert distributed.rank_streams(saved, 0) is saved
    r1, r2 = distributed.rank_streams(saved, 1), distributed.rank_streams(saved, 2)
    assert r1["step"] == 7 and r1["rng"] != saved["rng"] and r1["rng"] != r2["rng"]
    assert not torch.equal(r1["gen"], saved["gen"])
    assert distributed.rank_streams(saved, 1)["rng"] == r1["rng"]  # derived, not random


def test_a_stopped_fit_resumes_on_two_processes(demos, tmp_path, monkeypatch):
    """The existing resume, across process counts: a single-process fit stopped by SIGINT goes
    on from its saved state on 2 processes (every rank reads it), and ends once."""
    from test_train_state import _sigint_after_log

    from camp import CAMP
    from camp.train_state import FILE_NAME

    run = tmp_path / "run"
    _sigint_after_log(monkeypatch, "train", 50)
    with pytest.raises(KeyboardInterrupt, match="same run folder"):
        CAMP(preset="smoke", seed=0, verbose=False, warmup_steps=100,
             finetune_steps=100).fit(demos, run_dir=run)
    monkeypatch.undo()
    assert (run / FILE_NAME).exists()
    res = subprocess.run([sys.executable, "-m", "cli.main", "train", "--task", "Synthetic/Cue-v0",
                          "--demos", str(demos), "--method", "camp", "--preset", "smoke", "--set",
                          "warmup_steps=100", "--set", "finetune_steps=100", "--run-dir", str(run),
                          "--num-processes", "2"], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "resuming head at step 50" in res.stdout + res.stderr  # rank 0 says it, once
    assert (res.stdout + res.stderr).count("resuming") == 1
    steps = [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()
             if json.loads(line)["stage"] == "train"]
    # logged on from step 50, never from the start again (step 100 is logged twice in any CAMP
    # run: at the end of the warm-up and as a step)
    assert steps == sorted(steps) and steps.count(50) == 1 and steps[-1] == 200 and 60 in steps
    assert not (run / FILE_NAME).exists() and (run / "checkpoint" / "meta.json").exists()
