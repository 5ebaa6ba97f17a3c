"""``camp-cli train``: a run folder with config, metrics and a loadable checkpoint."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from cli.main import cli
from camp.data import DatasetWriter
from camp.base import load
from camp.synthetic import cue_dataset


def _write(path):
    ds = cue_dataset(6, 16, seed=0)
    with DatasetWriter(path, "Synthetic/Cue-v0", max_episode_steps=16) as w:
        for i, ep in enumerate(ds.episodes):
            w.add_episode({"state": ep.obs["state"]}, ep.actions, seed=i)
    return path


def test_train_writes_a_run_folder(tmp_path):
    demos = _write(tmp_path / "cue.h5")
    args = ["train", "--task", "Synthetic/Cue-v0", "--demos", str(demos), "--method", "camp-dft",
            "--preset", "smoke", "--out", str(tmp_path / "runs"), "--seed", "3", "--quiet",
            "--set", "pretrain_steps=5", "--set", "warmup_steps=3", "--set", "finetune_steps=3"]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    (run,) = list((tmp_path / "runs").iterdir())
    assert run.name.startswith("Synthetic_Cue-v0__camp-dft__3__")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["config"]["recon_target"] == "dft" and cfg["config"]["pretrain_steps"] == 5
    assert (run / "metrics.jsonl").read_text().strip()
    est = load(run / "checkpoint")
    assert est.seed == 3 and est.recon_target == "dft"
    assert est.predict({"state": np.zeros(2, np.float32)})[0].shape == (2,)


def test_train_refuses_demos_of_another_task(tmp_path):
    demos = _write(tmp_path / "cue.h5")
    res = CliRunner().invoke(cli, ["train", "--task", "MemoryT/PushT-v0", "--demos", str(demos),
                                   "--out", str(tmp_path / "runs"), "--preset", "smoke"])
    assert res.exit_code != 0
    assert "Synthetic/Cue-v0" in res.output
    res = CliRunner().invoke(cli, ["train", "--task", "Synthetic/Cue-v0", "--demos", str(demos),
                                   "--out", str(tmp_path / "runs"), "--method", "act2"])
    assert res.exit_code != 0 and "unknown method" in res.output


def test_policy_io_loads_a_saved_folder(tmp_path):
    from camp.base import load_policy
    from camp import CAMP

    est = CAMP(preset="smoke", seed=0, verbose=False, pretrain_steps=3, warmup_steps=2,
               finetune_steps=2).fit(cue_dataset(4, 16))
    est.save(tmp_path / "m")
    pol = load_policy(tmp_path / "m")
    obs = {"state": np.zeros(2, np.float32)}
    np.testing.assert_array_equal(pol.act(obs), est.as_policy().act(obs))
