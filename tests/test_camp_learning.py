"""What training must deliver, checked on its results: the pretrained memory holds the past, the
inference weights are the EMA of the training weights, the head listens to the memory code."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from diffusers.training_utils import EMAModel

from camp import CAMP, DiffusionPolicy
from camp.nn.memory import past_windows
from camp.synthetic import cue_dataset, cue_observations

FAST = dict(preset="smoke", verbose=False, pretrain_steps=30, warmup_steps=20, finetune_steps=20)


def test_pretrained_memory_reads_out_the_true_past_actions_on_held_out_episodes():
    """Memory pretraining is BPTT on the DCT coefficients of the past action window. Fed the
    executed steps of episodes it never saw (``observe``, the inference path), its readout must
    give back the actions actually taken at every past step: each one nearest to its true value
    among the five action levels of the cue task, and close in value."""
    torch.set_num_threads(1)
    est = CAMP(preset="smoke", seed=0, verbose=False, pretrain_steps=600, warmup_steps=1,
               finetune_steps=0).fit(cue_dataset(24, 16, seed=0))
    net, norm = est.model_, est.normalizer_
    dims = est.spec_["target_dims"]
    levels = norm.normalize("action", np.array([[v, 0.0] for v in (-1, -0.5, 0, 0.5, 1)],
                                               np.float32))[:, dims[0]]
    nearest = lambda x: np.abs(x[..., None] - levels).argmin(-1)  # noqa: E731
    accuracy, rmse = [], []
    for ep in cue_dataset(8, 16, seed=1).episodes:  # other noise draws: held-out episodes
        state, recon = None, []
        for t in range(ep.length):
            state = est.observe({"state": ep.obs["state"][t]}, ep.actions[t], state)
            h = torch.as_tensor(state["h"][:, -1])  # h_t of the top layer: has seen steps < t
            with torch.no_grad():
                recon.append(net.memory.basis.reconstruct(net.memory.coefficients(h))[0].numpy())
        truth = past_windows(torch.as_tensor(norm.normalize("action", ep.actions)[:, dims]),
                             est.spec_["window"]).numpy()
        # from t = 1 on (h_0 has seen nothing yet); slot j at t holds a_{t-1-j}
        recon, truth = np.stack(recon)[1:, :, 0], truth[1:, :, 0]
        accuracy.append(float((nearest(recon) == nearest(truth)).mean()))
        rmse.append(float(np.sqrt(((recon - truth) ** 2).mean())))
        # the cue the answer depends on, a_0 = 0.5 c, is held at every later step
        cue_slot = recon[np.arange(len(recon)), np.arange(len(recon))]
        assert np.all(np.sign(cue_slot) == ep.info["cue"]), ep.info
    assert min(accuracy) >= 0.95 and np.mean(accuracy) >= 0.97, accuracy
    assert max(rmse) < 0.15, rmse
    # an untrained memory does not: the test can tell
    blank = CAMP(preset="smoke", seed=0, verbose=False, pretrain_steps=0, warmup_steps=1,
                 finetune_steps=0).fit(cue_dataset(24, 16, seed=0))
    assert blank.history_["summary"]["rec_loss_after_training"] > \
        5 * est.history_["summary"]["rec_loss_after_training"]


@pytest.fixture
def ema_spy(monkeypatch):
    """The EMAModel instances the fits create (the real ones; only their creation is noted)."""
    made = []
    original = EMAModel.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(EMAModel, "__init__", init)
    return made


@pytest.mark.parametrize("cls", [CAMP, DiffusionPolicy])
def test_inference_weights_are_the_ema_weights(cls, ema_spy, tmp_path):
    """After ``fit``, predict runs on the EMA of the training weights (Diffusion Policy's
    inference weights), and the training weights are kept beside them, also on disk."""
    from safetensors.torch import load_file

    torch.set_num_threads(1)
    est = cls(seed=0, **FAST).fit(cue_dataset(12, 16, seed=0))
    (ema,) = ema_spy
    params = list(est.model_.named_parameters())
    assert len(ema.shadow_params) == len(params)
    for (name, p), shadow in zip(params, ema.shadow_params):
        assert torch.equal(p.detach(), shadow), name
    # the EMA differs from the training weights after 40 steps: the test can tell them apart
    head = [n for n, _ in params if n.startswith("head.")]
    assert any(not torch.equal(est.raw_state_[n], est.model_.state_dict()[n]) for n in head)
    saved = est.save(tmp_path / "m")
    inference, raw = load_file(str(saved / "model.safetensors")), load_file(str(saved / "model_raw.safetensors"))
    for name, shadow in zip((n for n, _ in params), ema.shadow_params):
        assert torch.equal(inference[name], shadow), name
        assert torch.equal(raw[name], est.raw_state_[name]), name
    # the actions come from those weights: the raw weights act differently
    obs = cue_observations(1)[:8]
    acted = np.stack([est.as_policy().act({"state": o}) for o in obs[:1]])
    est.model_.load_state_dict(est.raw_state_)
    est._init_inference()
    assert not np.array_equal(acted, np.stack([est.as_policy().act({"state": o}) for o in obs[:1]]))
