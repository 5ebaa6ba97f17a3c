"""``scripts/memory_gradients.py``: the gradient each loss sends into CAMP's LSTM."""

from __future__ import annotations

import math

import torch
from project_scripts import load_script

from camp import CAMP
from camp.synthetic import cue_dataset

FAST = dict(preset="smoke", verbose=False, pretrain_steps=30, warmup_steps=10, finetune_steps=10)


def test_every_loss_reaches_the_lstm_and_no_quantizer_sends_none():
    torch.set_num_threads(1)
    data = cue_dataset(8, 16, seed=0)
    grads = load_script("memory_gradients")
    with_vq = grads.gradient_norms(CAMP(seed=0, **FAST).fit(data), list(data), batches=2)
    for name in ("dp", "vq", "rec"):
        assert math.isfinite(with_vq[f"grad_{name}"]) and with_vq[f"grad_{name}"] > 0, with_vq
    no_vq = grads.gradient_norms(CAMP(seed=0, vq=False, **FAST).fit(data), list(data), batches=2)
    assert no_vq["grad_vq"] == 0.0 and no_vq["grad_dp"] > 0, no_vq
