"""The fit gap (camp.evaluation.generalization, camp-cli fit-gap): a head's loss on its training
demonstrations against held-out ones. The results quote it as evidence that CAMP's head fits its
training demonstrations by heart, so it must measure the policy's own weights and memory, at
fixed noise draws, and nothing else."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from camp import CAMP, DiffusionPolicy
from camp.data import DatasetWriter
from camp.evaluation.generalization import fit_gap, head_loss
from camp.synthetic import cue_dataset
from cli.main import cli

FAST = dict(preset="smoke", verbose=False, pretrain_steps=30, warmup_steps=20, finetune_steps=20)


@pytest.fixture(scope="module")
def cue():
    torch.set_num_threads(1)
    return cue_dataset(12, 16, seed=0), cue_dataset(6, 16, seed=1)


@pytest.fixture(scope="module")
def camp_model(cue):
    return CAMP(seed=0, **FAST).fit(cue[0])


def test_the_same_demos_on_both_sides_give_a_ratio_of_one_at_fixed_draws(cue, camp_model):
    train, held = cue
    eps = list(train)
    gap = fit_gap(camp_model, eps, eps, draws=2)
    assert gap.train_loss == gap.heldout_loss and gap.ratio == 1.0
    assert gap.train_steps == sum(len(ep.actions) for ep in eps)
    assert head_loss(camp_model, list(held), 2, seed=3) == head_loss(camp_model, list(held), 2, 3)
    assert head_loss(camp_model, list(held), 2, seed=3) != head_loss(camp_model, list(held), 2, 4)


def test_it_measures_the_trained_weights_and_the_memory_they_listen_to(cue, camp_model):
    """Training longer lowers the measured loss; a CAMP's loss depends on its memory codes."""
    train, held = list(cue[0]), list(cue[1])
    brief = DiffusionPolicy(seed=0, **{**FAST, "warmup_steps": 2, "finetune_steps": 0}).fit(cue[0])
    longer = DiffusionPolicy(seed=0, **{**FAST, "warmup_steps": 150, "finetune_steps": 150}
                             ).fit(cue[0])
    for eps in (train, held):
        assert head_loss(longer, eps, 2) < 0.5 * head_loss(brief, eps, 2)
    before = head_loss(camp_model, held, 2)
    with torch.no_grad():
        weight = camp_model.model_.code[0].weight
        saved = weight.clone()
        weight.mul_(0.0)  # the code the head sees is now a constant
        try:
            assert head_loss(camp_model, held, 2) != before
        finally:
            weight.copy_(saved)
    assert head_loss(camp_model, held, 2) == before


def test_only_a_future_chunk_diffusion_head_is_measured(cue):
    from camp import ACT

    with pytest.raises(ValueError, match="diffusion head"):
        head_loss(ACT(), list(cue[0]))
    with pytest.raises(ValueError, match="no demonstrations"):
        head_loss(CAMP(), [])


def _write(ds, path, env_id="Synthetic/Cue-v0"):
    with DatasetWriter(path, env_id, max_episode_steps=16) as w:
        for i, ep in enumerate(ds.episodes):
            w.add_episode({"state": ep.obs["state"]}, ep.actions, seed=i,
                          success=np.ones(len(ep.actions), bool))
    return str(path)


def test_cli_compares_models_on_the_same_steps(cue, camp_model, tmp_path):
    train = _write(cue[0], tmp_path / "train.h5")
    held = _write(cue[1], tmp_path / "held.h5")
    dp = DiffusionPolicy(seed=0, **FAST).fit(cue[0]).save(tmp_path / "dp")
    cm = camp_model.save(tmp_path / "camp")
    out = tmp_path / "gap.json"
    res = CliRunner().invoke(cli, ["fit-gap", "--policy", str(dp), "--policy", str(cm), "--demos",
                                   train, "--held-out", held, "--draws", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads(out.read_text())
    assert [m["model"] for m in report["models"]] == ["dp", "camp"]
    assert report["models"][1]["train_steps"] == 12 * 16
    assert report["models"][1]["heldout_steps"] == 6 * 16
    assert res.output.count("\n") == 4 and "held-out" in res.output.splitlines()[0]
    other = _write(cue[1], tmp_path / "other.h5", env_id="Synthetic/Other-v0")
    res = CliRunner().invoke(cli, ["fit-gap", "--policy", str(dp), "--demos", train,
                                   "--held-out", other])
    assert res.exit_code != 0 and "same task" in res.output
