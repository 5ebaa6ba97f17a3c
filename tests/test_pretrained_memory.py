"""One memory pretraining for several finetunings (``camp.policies.camp.pretrained``): a fit
that takes another's pretrained memory ends exactly as the fit that pretrains it itself."""

from __future__ import annotations

import json

import pytest
import torch

from camp import CAMP, DiffusionPolicy
from camp.policies.camp.pretrained import FILE_NAME
from camp.synthetic import cue_dataset

# these short pretrainings learn little, as the fit warns; that is not what is tested here
pytestmark = pytest.mark.filterwarnings("ignore:memory pretraining ended")

FAST = dict(preset="smoke", verbose=False, pretrain_steps=30, warmup_steps=20, finetune_steps=20)
# a head variant: another commitment, memory learning rate, code dropout, length, U-Net width
# and codebook
VARIANT = dict(FAST, commitment=0.01, alpha=0.5, code_dropout=0.2, finetune_steps=30,
               down_dims=(16, 32), codebook_size=16)


@pytest.fixture(scope="module")
def data():
    return cue_dataset(12, 16, seed=0)


@pytest.fixture(scope="module")
def source(data, tmp_path_factory):
    """A fit that pretrains its memory (and keeps it in its run folder)."""
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("source") / "run"
    CAMP(seed=0, **FAST).fit(data, run_dir=run)
    return run


def _metrics(run_dir):
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k != "time"} for line in lines]


def test_a_finished_fit_keeps_its_pretrained_memory(source):
    assert (source / FILE_NAME).exists()
    assert (source / "checkpoint").is_dir() and not (source / "train_state.pt").exists()


def test_variant_from_the_pretrained_memory_equals_its_own_pretraining(data, source, tmp_path):
    scratch = CAMP(seed=0, **VARIANT).fit(data, run_dir=tmp_path / "scratch")
    taken = CAMP(seed=0, **VARIANT).fit(data, run_dir=tmp_path / "taken", memory_from=source)
    for name, value in scratch.model_.state_dict().items():
        assert torch.equal(value, taken.model_.state_dict()[name]), name
    assert _metrics(tmp_path / "taken") == _metrics(tmp_path / "scratch")
    rec = "pretrain_final_loss_rec"
    assert taken.history_["summary"][rec] == scratch.history_["summary"][rec]
    # the taking fit keeps the pretraining too, so it can serve the next variant
    assert (tmp_path / "taken" / FILE_NAME).exists()
    # and the checkpoint's configuration is the variant's own: the file is a cache, not a setting
    assert taken.config_ == scratch.config_


def test_the_file_itself_and_no_run_folder_work_too(data, source):
    with_file = CAMP(seed=0, **VARIANT).fit(data, memory_from=source / FILE_NAME)
    scratch = CAMP(seed=0, **VARIANT).fit(data)
    for name, value in scratch.model_.state_dict().items():
        assert torch.equal(value, with_file.model_.state_dict()[name]), name


@pytest.mark.parametrize("change,named", [
    (dict(pretrain_lr=1e-2), "pretrain_lr"),       # the pretraining itself
    (dict(seed=1), "seed"),
    (dict(hidden_dim=16), "hidden_dim"),            # the memory itself
])
def test_another_settings_pretraining_is_refused_naming_it(data, source, tmp_path, change, named):
    kw = dict(FAST, seed=0)
    kw.update(change)
    with pytest.raises(ValueError, match=named):
        CAMP(**kw).fit(data, run_dir=tmp_path / "run", memory_from=source)
    assert not (tmp_path / "run" / "checkpoint").exists()


def test_other_demonstrations_are_refused(source):
    with pytest.raises(ValueError, match="the demonstrations"):
        CAMP(seed=0, **FAST).fit(cue_dataset(12, 16, seed=1), memory_from=source)


def test_methods_without_a_pretraining_say_so(data, source, tmp_path):
    with pytest.raises(ValueError, match="is for CAMP"):
        DiffusionPolicy(seed=0, **FAST).fit(data, memory_from=source)
    with pytest.raises(ValueError, match="no memory pretraining"):
        CAMP(seed=0, **dict(FAST, schedule="joint")).fit(data, memory_from=source)
    with pytest.raises(FileNotFoundError, match=FILE_NAME):
        CAMP(seed=0, **FAST).fit(data, memory_from=tmp_path)


def test_a_setting_that_changes_the_initial_memory_is_caught_by_the_start_digest(
        data, tmp_path, monkeypatch):
    """Were a key that changes the memory's build (its width) taken for a head-only one, the
    start digest would still refuse the file."""
    from camp.policies.camp import pretrained

    monkeypatch.setattr(pretrained, "HEAD_TRAINING_ONLY",
                        pretrained.HEAD_TRAINING_ONLY | {"num_layers"})
    CAMP(seed=0, **FAST).fit(data, run_dir=tmp_path / "source")
    with pytest.raises(ValueError, match="initial weights or random streams"):
        CAMP(seed=0, **dict(FAST, num_layers=1)).fit(data, memory_from=tmp_path / "source")


def test_cli_train_takes_it_and_refuses_another_settings(data, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from click.testing import CliRunner

    from camp.data import DatasetWriter
    from cli.main import cli

    ROOT = Path(__file__).resolve().parents[1]
    demos = tmp_path / "cue.h5"
    with DatasetWriter(demos, "Synthetic/Cue-v0", max_episode_steps=16) as w:
        for i, ep in enumerate(data.episodes):
            w.add_episode({"state": ep.obs["state"]}, ep.actions, seed=i)
    args = ["train", "--task", "Synthetic/Cue-v0", "--demos", str(demos), "--preset", "smoke",
            "--quiet", "--set", "pretrain_steps=30", "--set", "warmup_steps=20",
            "--set", "finetune_steps=20"]
    # the source in a process of its own: what a variant takes was written by another process
    res = subprocess.run([sys.executable, "-m", "cli.main", *args, "--run-dir",
                          str(tmp_path / "source")], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    res = CliRunner().invoke(cli, args + ["--run-dir", str(tmp_path / "variant"), "--set",
                                          "commitment=0.01", "--memory-from",
                                          str(tmp_path / "source")])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(cli, args + ["--run-dir", str(tmp_path / "scratch"), "--set",
                                          "commitment=0.01"])
    assert res.exit_code == 0, res.output
    weights = "checkpoint/model.safetensors"
    assert (tmp_path / "variant" / weights).read_bytes() == (tmp_path / "scratch" / weights).read_bytes()
    res = CliRunner().invoke(cli, args + ["--run-dir", str(tmp_path / "other"), "--set",
                                          "pretrain_lr=0.01", "--memory-from",
                                          str(tmp_path / "source")])
    assert res.exit_code == 2 and "pretrain_lr" in res.output and "--memory-from" in res.output


def test_bench_jobs_take_the_pretraining_of_another_bench(tmp_path, capsys):
    """A head-training variant of a bench (another commitment), its camp job and its
    camp-freeze job take the first bench's camp pretraining; its dp job trains as ever."""
    from camp.evaluation.bench import BenchConfig, run_bench

    base = BenchConfig(suite="memory-t", preset="smoke", out=tmp_path / "first",
                       tasks=["MemoryT/MultiGoals-v0"], methods=["camp"], n_demos=2,
                       eval_episodes=1, train_seeds=[0], obs_mode="keypoints", n_videos=0)
    run_bench(base, progress=False)
    capsys.readouterr()
    variant = BenchConfig(suite="memory-t", preset="smoke", out=tmp_path / "variant",
                          tasks=["MemoryT/MultiGoals-v0"], methods=["camp", "camp-freeze", "dp"],
                          n_demos=2, eval_episodes=1, train_seeds=[0], obs_mode="keypoints",
                          n_videos=0, overrides={"commitment": 0.01},
                          memory_from=tmp_path / "first")
    summary = run_bench(variant, progress=False)
    log = capsys.readouterr().out
    source = tmp_path / "first" / "runs" / "MemoryT_MultiGoals-v0__camp__2__s0" / FILE_NAME
    assert log.count(f"memory pretraining taken from {source}") == 2, log
    assert set(summary["tasks"]["MemoryT/MultiGoals-v0"]) == {"camp", "camp-freeze", "dp"}
    assert "--memory-from" in summary["command"]


def test_a_pretraining_stopped_and_resumed_keeps_the_same_file(data, source, tmp_path,
                                                               monkeypatch):
    import os
    import signal

    from camp.training import MetricLogger

    original = MetricLogger.log

    def log(self, stage, step, metrics):
        original(self, stage, step, metrics)
        if (stage, step) == ("pretrain", 10):
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(MetricLogger, "log", log)
    with pytest.raises(KeyboardInterrupt):
        CAMP(seed=0, **FAST).fit(data, run_dir=tmp_path / "run")
    monkeypatch.undo()
    assert not (tmp_path / "run" / FILE_NAME).exists()
    CAMP(seed=0, **FAST).fit(data, run_dir=tmp_path / "run")
    mine = torch.load(tmp_path / "run" / FILE_NAME, weights_only=True)
    theirs = torch.load(source / FILE_NAME, weights_only=True)
    assert mine["start_digest"] == theirs["start_digest"]
    assert mine["setting_key"] == theirs["setting_key"]
    for name, value in theirs["weights"].items():
        assert torch.equal(value, mine["weights"][name]), name
