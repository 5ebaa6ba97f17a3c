"""Resumable training: a fit stopped by a real SIGINT and run again ends as an unstopped one."""

from __future__ import annotations

import json
import os
import re
import signal
from pathlib import Path

import pytest
import torch

from camp import CAMP, DiffusionPolicy
from camp.data import Dataset
from camp.synthetic import cue_dataset
from camp.train_state import FILE_NAME
from camp.training import MetricLogger

FAST = dict(preset="smoke", verbose=False, pretrain_steps=30, warmup_steps=20, finetune_steps=20)


@pytest.fixture(scope="module")
def data():
    return cue_dataset(12, 16, seed=0)


@pytest.fixture(scope="module")
def reference(data, tmp_path_factory):
    """Uninterrupted fits, one per method, with a run folder like the resumed ones."""
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("reference")
    return {"camp": CAMP(seed=0, **FAST).fit(data, run_dir=out / "camp"),
            "dp": DiffusionPolicy(seed=0, **FAST).fit(data, run_dir=out / "dp")}


def _sigint_after_log(monkeypatch, stage: str, step: int, sig: int = signal.SIGINT) -> None:
    """Send this process a real signal (SIGINT: Ctrl-C) right after the log line of (stage, step)."""
    original = MetricLogger.log

    def log(self, st, sp, metrics):
        original(self, st, sp, metrics)
        if (st, sp) == (stage, step):
            os.kill(os.getpid(), sig)

    monkeypatch.setattr(MetricLogger, "log", log)


def _metrics(run_dir):
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k != "time"} for line in lines]


@pytest.mark.parametrize("method,stage,step,sig", [
    ("camp", "pretrain", 10, signal.SIGINT),  # inside memory pretraining
    ("camp", "train", 10, signal.SIGINT),     # head warm-up, memory frozen (cached hidden states)
    ("camp", "train", 30, signal.SIGTERM),    # finetuning, memory unfrozen; what a scheduler sends
    ("dp", "train", 20, signal.SIGTERM),
])
def test_interrupted_fit_resumes_bit_for_bit(data, reference, tmp_path, monkeypatch, method,
                                             stage, step, sig):
    cls = CAMP if method == "camp" else DiffusionPolicy
    run_dir = tmp_path / "run"
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    _sigint_after_log(monkeypatch, stage, step, sig)
    with pytest.raises(KeyboardInterrupt, match="same run folder"):
        cls(seed=0, **FAST).fit(data, run_dir=run_dir)
    assert (run_dir / FILE_NAME).exists()
    saved = torch.load(run_dir / FILE_NAME, weights_only=True)
    assert (saved["stage"], saved["step"]) == ("pretrain" if stage == "pretrain" else "head", step)
    assert {s: signal.getsignal(s) for s in handlers} == handlers  # handlers given back
    monkeypatch.undo()

    resumed = cls(seed=0, **FAST).fit(data, run_dir=run_dir)
    ref = reference[method]
    for name, value in ref.model_.state_dict().items():
        assert torch.equal(value, resumed.model_.state_dict()[name]), name
    assert _metrics(run_dir) == _metrics(ref.run_dir_)
    assert not (run_dir / FILE_NAME).exists()  # the finished fit leaves only its checkpoint
    assert (run_dir / "checkpoint").is_dir()


@pytest.mark.parametrize("other", ["seed", "config", "task"])
def test_state_of_another_setting_is_refused_and_kept(data, tmp_path, monkeypatch, other):
    """Another seed, another configuration or the same actions recorded for another task: the
    saved state is refused, and neither it nor the run's config.json is touched."""
    run_dir = tmp_path / "run"
    _sigint_after_log(monkeypatch, "train", 10)
    with pytest.raises(KeyboardInterrupt):
        CAMP(seed=0, **FAST).fit(data, run_dir=run_dir)
    monkeypatch.undo()
    config = (run_dir / "config.json").read_text()
    est, again = CAMP(seed=0, **FAST), data
    if other == "seed":
        est = CAMP(seed=1, **FAST)
    elif other == "config":
        est = CAMP(seed=0, **{**FAST, "lr": 5e-4})
    else:
        again = Dataset(data.episodes, env_id="Synthetic/OtherCue-v0", env_kwargs=data.env_kwargs)
    with pytest.raises(ValueError, match="another setting"):
        est.fit(again, run_dir=run_dir)
    assert (run_dir / FILE_NAME).exists() and (run_dir / "config.json").read_text() == config


def test_a_stop_asked_after_the_last_step_keeps_the_finished_fit(data, reference, tmp_path,
                                                                 monkeypatch):
    """Ctrl-C while the final summary is written: the fit is saved whole, and the interruption
    says where."""
    run_dir = tmp_path / "run"
    _sigint_after_log(monkeypatch, "summary", 40)
    with pytest.raises(KeyboardInterrupt, match=re.escape(f"finished fit is in {run_dir / 'checkpoint'}")):
        DiffusionPolicy(seed=0, **FAST).fit(data, run_dir=run_dir)
    monkeypatch.undo()
    assert not (run_dir / FILE_NAME).exists()
    saved = DiffusionPolicy.load(run_dir / "checkpoint")
    for name, value in reference["dp"].model_.state_dict().items():
        assert torch.equal(value, saved.model_.state_dict()[name]), name


def test_unreadable_state_names_the_fix(data, tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / FILE_NAME).write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="delete it"):
        CAMP(seed=0, **FAST).fit(data, run_dir=run_dir)


def test_image_fit_with_random_crops_resumes_bit_for_bit(tmp_path, monkeypatch):
    """Random crops draw from the trainer's generator: the resumed fit draws the same ones."""
    from camp.synthetic import cue_image_dataset

    ds = cue_image_dataset(6, 8, 96)
    fast = dict(preset="smoke", verbose=False, pretrain_steps=10, warmup_steps=6,
                finetune_steps=6, memory_batch_size=4, batch_size=16, image_crop=0.75)
    ref = CAMP(seed=0, **fast).fit(ds, run_dir=tmp_path / "ref")
    _sigint_after_log(monkeypatch, "train", 10)
    with pytest.raises(KeyboardInterrupt):
        CAMP(seed=0, **fast).fit(ds, run_dir=tmp_path / "run")
    monkeypatch.undo()
    resumed = CAMP(seed=0, **fast).fit(ds, run_dir=tmp_path / "run")
    for name, value in ref.model_.state_dict().items():
        assert torch.equal(value, resumed.model_.state_dict()[name]), name


def test_cli_train_stopped_then_resumed_with_run_dir(data, tmp_path, monkeypatch):
    from click.testing import CliRunner

    from camp.data import DatasetWriter
    from cli.main import cli

    demos = tmp_path / "cue.h5"
    with DatasetWriter(demos, "Synthetic/Cue-v0", max_episode_steps=16) as w:
        for i, ep in enumerate(data.episodes):
            w.add_episode({"state": ep.obs["state"]}, ep.actions, seed=i)
    run_dir = tmp_path / "run"
    args = ["train", "--task", "Synthetic/Cue-v0", "--demos", str(demos), "--preset", "smoke",
            "--quiet", "--set", "pretrain_steps=30", "--set", "warmup_steps=20",
            "--set", "finetune_steps=20"]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2 and "--out" in res.output and "--run-dir" in res.output
    _sigint_after_log(monkeypatch, "train", 10)
    res = CliRunner().invoke(cli, args + ["--run-dir", str(run_dir)])
    assert res.exit_code == 130, res.output
    assert f"--run-dir {run_dir}" in res.output and (run_dir / FILE_NAME).exists()
    monkeypatch.undo()
    res = CliRunner().invoke(cli, args + ["--run-dir", str(run_dir)])
    assert res.exit_code == 0, res.output
    assert (run_dir / "checkpoint").is_dir() and not (run_dir / FILE_NAME).exists()
    # the same command once more does not train again over the finished checkpoint
    weights = run_dir / "checkpoint" / "model.safetensors"
    before = (weights.stat().st_mtime_ns, weights.read_bytes())
    res = CliRunner().invoke(cli, args + ["--run-dir", str(run_dir)])
    assert res.exit_code == 0 and "finished: nothing to do" in res.output, res.output
    assert "camp-cli eval" in res.output
    # another setting or seed into that folder is refused, and the checkpoint is left as it was
    for extra, named in ((["--set", "lr=0.005"], "lr="), (["--seed", "3"], "seed=0 there, 3 here")):
        res = CliRunner().invoke(cli, args + ["--run-dir", str(run_dir)] + extra)
        assert res.exit_code == 2 and "finished training of another setting" in res.output
        assert named in res.output and "new --run-dir" in res.output, res.output
    assert (weights.stat().st_mtime_ns, weights.read_bytes()) == before


def test_cli_bench_stopped_in_training_resumes_by_the_same_command(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from cli.main import cli

    args = ["bench", "--preset", "smoke", "--task", "MemoryT/MultiGoals-v0", "--method", "dp",
            "--demos", "2", "--episodes", "1", "--train-seed", "0", "--workers", "1",
            "--obs-mode", "keypoints", "--out", str(tmp_path), "--quiet"]
    _sigint_after_log(monkeypatch, "train", 20)
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 130 and "the same command resumes" in res.output, res.output
    run_dir = tmp_path / "runs" / "MemoryT_MultiGoals-v0__dp__2__s0"
    assert (run_dir / FILE_NAME).exists() and not list((tmp_path / "evals").glob("*.json"))
    before = (run_dir / "metrics.jsonl").read_text().splitlines()
    monkeypatch.undo()
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    after = (run_dir / "metrics.jsonl").read_text().splitlines()
    assert after[:len(before)] == before  # the same records, times included: resumed, not redone
    assert len(after) > len(before) and not (run_dir / FILE_NAME).exists()
    assert (tmp_path / "evals" / "MemoryT_MultiGoals-v0__dp__2__s0.json").exists()


def test_sigterm_from_outside_stops_camp_cli_train_which_resumes(data, tmp_path):
    """A real SIGTERM from another process (a job scheduler, ``kill``) stops ``camp-cli train``
    mid-training: it saves its state, says how to resume, exits 130, and the same command goes
    on from the saved step to the end."""
    import subprocess
    import sys
    import time

    from camp.data import DatasetWriter

    demos = tmp_path / "cue.h5"
    with DatasetWriter(demos, "Synthetic/Cue-v0", max_episode_steps=16) as w:
        for i, ep in enumerate(data.episodes):
            w.add_episode({"state": ep.obs["state"]}, ep.actions, seed=i)
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "cli.main", "train", "--task", "Synthetic/Cue-v0", "--demos",
           str(demos), "--preset", "smoke", "--quiet", "--run-dir", str(run_dir),
           "--set", "pretrain_steps=30", "--set", "warmup_steps=40", "--set", "finetune_steps=80",
           "--set", "log_every=10"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, cwd=Path(__file__).parents[1])
    metrics = run_dir / "metrics.jsonl"
    deadline = time.monotonic() + 300
    while not (metrics.exists() and '"stage": "train"' in metrics.read_text()):
        assert proc.poll() is None, proc.communicate()[0]
        assert time.monotonic() < deadline, "the training never started"
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=300)[0]
    assert proc.returncode == 130, out
    assert f"--run-dir {run_dir}" in out
    saved = torch.load(run_dir / FILE_NAME, weights_only=True)
    assert saved["stage"] == "head" and 0 < saved["step"] < 120, out
    before = metrics.read_text().splitlines()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=Path(__file__).parents[1],
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    after = metrics.read_text().splitlines()
    assert after[:len(before)] == before and len(after) > len(before)  # went on, did not redo
    steps = [json.loads(line)["step"] for line in after[len(before):] if '"stage": "train"' in line]
    assert steps and min(steps) > saved["step"] - 1
    assert (run_dir / "checkpoint" / "model.safetensors").exists() and not (run_dir / FILE_NAME).exists()


def test_sigterm_to_a_jobs_bench_reaches_its_workers_which_save(tmp_path):
    """``camp-cli bench --jobs 2`` stopped by a SIGTERM to its own process (what ``kill PID``
    or a scheduler sends; the workers are not in its reach) passes the stop to both workers:
    each saves its training state, the bench waits for them, says how to resume and exits 130
    with no worker left running."""
    import subprocess
    import sys
    import time

    cmd = [sys.executable, "-m", "cli.main", "bench", "--preset", "smoke", "--task",
           "MemoryT/MultiGoals-v0", "--method", "dp", "--demos", "2", "--episodes", "1",
           "--train-seed", "0", "--train-seed", "1", "--obs-mode", "keypoints", "--videos", "0",
           "--set", "finetune_steps=100000", "--set", "log_every=10", "--jobs", "2",
           "--out", str(tmp_path), "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, cwd=Path(__file__).parents[1])
    runs = [tmp_path / "runs" / f"MemoryT_MultiGoals-v0__dp__2__s{seed}" for seed in (0, 1)]
    deadline = time.monotonic() + 300
    while not all((r / "metrics.jsonl").exists() and '"stage": "train"' in
                  (r / "metrics.jsonl").read_text() for r in runs):
        assert proc.poll() is None, proc.communicate()[0]
        assert time.monotonic() < deadline, "the trainings never started"
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=300)[0]
    assert proc.returncode == 130 and "the same command resumes" in out, out
    for r in runs:
        saved = torch.load(r / FILE_NAME, weights_only=True)
        assert saved["stage"] == "head" and 0 < saved["step"] < 100000
    workers = [c for c in Path("/proc").glob("[0-9]*/cmdline")
               if b"--shard" in _read_or_empty(c) and str(tmp_path).encode() in _read_or_empty(c)]
    assert not workers, "a worker outlived the bench"


def _read_or_empty(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError:  # the process ended meanwhile
        return b""


@pytest.mark.parametrize("minutes", [None, 2.0])
def test_the_state_is_saved_every_save_every_minutes(data, tmp_path, monkeypatch, minutes):
    """On a clock that moves a minute a reading, the state is written (to disk, by this one
    process) every ``save_every_minutes`` (5 unless given); no snapshot is taken unless asked."""
    import camp.train_state as ts

    clock = iter(range(0, 10**8, 60))
    monkeypatch.setattr(ts.time, "monotonic", lambda: float(next(clock)))
    saved_at, original = [], ts.TrainState.save

    def save(self, stage, step, parts):
        original(self, stage, step, parts)
        assert self.path.exists()
        saved_at.append(self._last_save)

    monkeypatch.setattr(ts.TrainState, "save", save)
    run_dir = tmp_path / "run"
    kwargs = {} if minutes is None else {"save_every_minutes": minutes}
    DiffusionPolicy(seed=0, **FAST).fit(data, run_dir=run_dir, **kwargs)
    gaps = {b - a for a, b in zip(saved_at, saved_at[1:])}
    every_s = 60 * (5.0 if minutes is None else minutes)
    # due at the first reading `every_s` after the last save, which then reads the clock once more
    assert len(saved_at) > 3 and gaps == {every_s + 60}
    assert not (run_dir / "snapshots").exists()
