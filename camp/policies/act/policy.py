"""The ACT estimator: Action Chunking with Transformers (Zhao et al., 2023), the paper's baseline.

ACT sees the current observation only (no history, no memory) and predicts a chunk of
``horizon`` actions. Inference: ``z = 0``, so the same observation always gives the same chunk
(``deterministic`` has nothing to choose). Either the queue executes ``n_action_steps`` of each
chunk before the next plan, or, with ``temporal_ensemble_coeff`` set (and ``n_action_steps =
1``), the policy plans at every step and executes the weighted mean of every chunk's prediction
for this step, weights ``exp(-coeff * i)`` with ``i = 0`` the oldest prediction (ACT's
temporal ensembling). The state holds the step counter, the queue, and for the ensemble the
running mean of the predictions for the next ``horizon`` steps (``ens``) and how many chunks
each of them has seen (``ens_count``).

Observations share the other policies' normalization: low-dim parts min-max to ``[-1, 1]``,
images as ``uint8`` into the trunk.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from camp.base import BasePolicy
from camp.policies.act.configuration import PRESETS, validate
from camp.policies.act.modeling import ACTNetwork
from camp.policies.act.training import ACTTrainer


@dataclass(eq=False, repr=False)
class ACT(BasePolicy):
    """ACT (parameters of :class:`camp.base.BasePolicy`, and:)

    Parameters
    ----------
    horizon, n_action_steps
        Chunk length ``H`` and how many of its actions are executed before the next plan.
    temporal_ensemble_coeff
        None: no ensembling; ACT's value is 0.01 (with ``n_action_steps=1``).
    dim_model, n_heads, dim_feedforward
        Transformer width, attention heads, feed-forward width.
    n_encoder_layers, n_decoder_layers, n_vae_encoder_layers
        Layers of the encoder, the decoder and the CVAE encoder.
    latent_dim, kl_weight
        Size of the style variable ``z`` and the weight of its KL term.
    dropout
        In every transformer layer.
    encoder_width, image_crop, image_size
        ResNet-18 trunk width (64 = ResNet-18), crop fraction (random in training) and the
        side images are resized to first (None: as recorded).
    steps, lr, lr_backbone, weight_decay, batch_size, grad_clip_norm, log_every
        Training steps, AdamW learning rates (the image trunk's), weight decay, samples per
        step, gradient-norm clip, metric interval.
    """

    horizon: int | None = None
    n_action_steps: int | None = None
    temporal_ensemble_coeff: float | None = None
    dim_model: int | None = None
    n_heads: int | None = None
    dim_feedforward: int | None = None
    n_encoder_layers: int | None = None
    n_decoder_layers: int | None = None
    n_vae_encoder_layers: int | None = None
    latent_dim: int | None = None
    kl_weight: float | None = None
    dropout: float | None = None
    encoder_width: int | None = None
    image_crop: float | None = None
    image_size: int | None = None
    steps: int | None = None
    lr: float | None = None
    lr_backbone: float | None = None
    weight_decay: float | None = None
    batch_size: int | None = None
    grad_clip_norm: float | None = None
    log_every: int | None = None

    _method = "act"
    _presets = PRESETS
    _trainer = ACTTrainer
    _network_class = ACTNetwork

    def _configure(self, cfg: dict[str, Any]) -> None:
        cfg["n_obs_steps"] = 1  # ACT sees the current observation only
        validate(cfg)

    def _train(self, trainer: ACTTrainer
               ) -> tuple[dict[str, torch.Tensor], dict[str, float], int]:
        steps = int(trainer.cfg["steps"])
        trainer.train(steps, int(self.seed))
        raw_state = {k: v.detach().clone() for k, v in trainer.net.state_dict().items()}
        return raw_state, dict(trainer.summary), steps

    # --- inference -------------------------------------------------------------------------
    def initial_state(self, n: int = 1) -> dict[str, np.ndarray]:
        """A fresh state for ``n`` rows (what ``predict(state=None)`` starts from)."""
        self._check_fitted()
        cfg, a = self.config_, self.spec_["action_dim"]
        state = {"t": np.zeros(n, np.int64),
                 "queue": np.zeros((n, cfg["n_action_steps"], a), np.float32),
                 "queue_len": np.zeros(n, np.int64)}
        if cfg["temporal_ensemble_coeff"] is not None:
            state["ens"] = np.zeros((n, cfg["horizon"], a), np.float32)
            state["ens_count"] = np.zeros((n, cfg["horizon"]), np.int64)
        return state

    def _chunks(self, low: torch.Tensor, images: dict[str, torch.Tensor], rows: np.ndarray
                ) -> np.ndarray:
        """Raw action chunks ``(R, H, A)`` of ``rows`` with ``z = 0``."""
        idx = torch.as_tensor(rows, device=self.device_)
        z = torch.zeros(len(rows), self.model_.latent_dim, device=self.device_)
        chunk = self.model_(low[idx], {k: v[idx] for k, v in images.items()}, z)
        return self.normalizer_.unnormalize("action", chunk).cpu().numpy()

    def _ensemble(self, state: dict[str, np.ndarray], chunk: np.ndarray) -> np.ndarray:
        """Fold this step's chunks into the running means; the mean for this step."""
        coeff = float(self.config_["temporal_ensemble_coeff"])
        h = chunk.shape[1]
        w = np.exp(-coeff * np.arange(h + 1))  # weight of the i-th prediction of a step
        cum = np.concatenate([[0.0], np.cumsum(w)])  # sum of the first i weights
        c = state["ens_count"]
        mean = (state["ens"] * cum[c][..., None] + w[c][..., None] * chunk) / cum[c + 1][..., None]
        action = mean[:, 0].astype(np.float32)
        state["ens"] = np.concatenate([mean[:, 1:], np.zeros_like(mean[:, :1])], 1).astype(
            np.float32)
        state["ens_count"] = np.concatenate([c[:, 1:] + 1, np.zeros_like(c[:, :1])], 1)
        return action

    def _advance(self, obs: Any, state: dict[str, np.ndarray] | None, episode_start: Any,
                 deterministic: bool, executed: Any
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        self._check_fitted()
        cfg = self.config_
        low, images, n, batched = self._obs_tensors(obs)
        state = self._start(state, n, episode_start)
        ensemble = cfg["temporal_ensemble_coeff"] is not None
        with torch.inference_mode():
            if executed is not None:
                action = self._executed(executed, n)
                state["queue_len"][:] = 0  # the plan is stale once someone else acted
                if ensemble:
                    state["ens"][:] = 0.0
                    state["ens_count"][:] = 0
            elif ensemble:
                action = self._ensemble(state, self._chunks(low, images, np.arange(n)))
            else:
                need = np.nonzero(state["queue_len"] == 0)[0]
                if len(need):
                    state["queue"][need] = self._chunks(low, images, need)[
                        :, : cfg["n_action_steps"]]
                    state["queue_len"][need] = cfg["n_action_steps"]
                action = state["queue"][:, 0].copy()
                state["queue"] = np.roll(state["queue"], -1, axis=1)
                state["queue_len"] = state["queue_len"] - 1
        state["t"] = state["t"] + 1
        return (action if batched else action[0]), state
