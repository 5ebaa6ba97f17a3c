"""The PTP estimator: Diffusion Policy over a long observation history, predicting the past too.

Past-Token Prediction (Torne, Tang, Liu and Finn, 2025, "Learning Long-Context Diffusion
Policies via Past-Token Prediction"): a diffusion policy that sees the last ``k`` observations
and denoises the ``k - 1`` past actions of that window with the future chunk, so that its
representation has to keep what the history says about what was done. Everything else is
Diffusion Policy's (encoders, head, training, seeded DDIM noise), so that it compares with CAMP
and DP on the memory mechanism alone.

What is not here: the paper trains its image encoder on a short context first and then the head
on cached, frozen embeddings of long histories (a speed-up for images), and conditions a
transformer head; this one uses Diffusion Policy's U-Net head and trains end to end.

Inference. The observation history is Diffusion Policy's; the state adds ``act_hist``, the last
``P`` executed actions (normalized), for the optional past-action input and for the test-time
verification (``verify_samples``): of several sampled chunks, the one whose past part is nearest
(mean squared error over the slots inside the episode) to what was executed is kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from camp.policies.dp.policy import DiffusionEstimator
from camp.policies.ptp.configuration import HISTORY_STEPS, PRESETS, validate
from camp.policies.ptp.modeling import PTPNetwork
from camp.policies.ptp.training import PTPTrainer


@dataclass(eq=False, repr=False)
class PTP(DiffusionEstimator):
    """Past-Token Prediction on Diffusion Policy's head.

    Parameters
    ----------
    preset, seed, device, verbose, obs_keys, n_obs_steps, ..., log_every
        As :class:`DiffusionEstimator`; ``n_obs_steps`` is the history ``k`` (default 17).
    past_action_weight
        Weight of the past slots in the loss (1 = PTP, 0 = future only).
    past_action_input
        The executed past actions join the condition.
    verify_samples
        Chunks sampled per plan for the test-time verification (1 = off).
    """

    past_action_weight: float | None = None
    past_action_input: bool | None = None
    verify_samples: int | None = None

    _method = "ptp"
    _presets = PRESETS
    _default_n_obs_steps = HISTORY_STEPS
    _trainer = PTPTrainer
    _network_class = PTPNetwork

    def _configure(self, cfg: dict[str, Any]) -> None:
        super()._configure(cfg)
        if cfg.get("relative_actions") is not None:
            raise ValueError("PTP predicts past and future actions in one absolute chunk: "
                             "relative_actions is for DP and CAMP; leave it None")
        cfg["past_action_input"] = bool(cfg["past_action_input"])
        validate(cfg)

    # --- inference --------------------------------------------------------------------------
    def initial_state(self, n: int = 1) -> dict[str, np.ndarray]:
        state = super().initial_state(n)
        state["act_hist"] = np.zeros((n, self.model_.past_steps, self.spec_["action_dim"]),
                                     np.float32)
        return state

    def _valid(self, t: np.ndarray) -> torch.Tensor:
        return self.model_.past_valid(torch.as_tensor(t, device=self.device_))

    def _context(self, enc: dict[str, torch.Tensor], state: dict[str, np.ndarray],
                 t: np.ndarray) -> torch.Tensor | None:
        if not self.config_["past_action_input"]:
            return None
        past = torch.as_tensor(state["act_hist"], device=self.device_)
        return self.model_.past_context(past, self._valid(t))

    def _remember(self, enc: dict[str, torch.Tensor], action: np.ndarray,
                  state: dict[str, np.ndarray]) -> None:
        a = self.normalizer_.normalize("action", np.asarray(action, np.float32))
        state["act_hist"] = np.concatenate([state["act_hist"][:, 1:], a[:, None]], axis=1)

    def _sample_chunk(self, rows: np.ndarray, cond: torch.Tensor, state: dict[str, np.ndarray],
                      deterministic: bool) -> torch.Tensor:
        """Plan ``verify_samples`` chunks per row, keep the one whose past slots are nearest to
        the executed actions, and return its future part."""
        n = int(self.config_["verify_samples"])
        past = self.model_.past_steps
        t, keys = state["t"], state["noise_key"]
        noise = torch.cat([self._noise(rows, t, keys, deterministic, i) for i in range(n)])
        chunks = self.model_.head.sample(cond.repeat(n, 1), noise, self._head_forward())
        chunks = chunks.unflatten(0, (n, len(rows)))  # (S, R, P + H, A)
        best = torch.zeros(len(rows), dtype=torch.long, device=chunks.device)
        if n > 1:
            executed = torch.as_tensor(state["act_hist"][rows], device=chunks.device)
            valid = self._valid(t[rows]).to(chunks.dtype)  # (R, P)
            err = ((chunks[:, :, :past] - executed[None]) ** 2).mean(-1)  # (S, R, P)
            score = (err * valid[None]).sum(-1) / valid.sum(-1).clamp(min=1.0)[None]
            best = score.argmin(0)
        return chunks[best, torch.arange(len(rows), device=chunks.device), past:]
