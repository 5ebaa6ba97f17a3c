"""Diffusion Policy's network: observation encoders and a diffusion action head.

Data flow (``o`` raw observations, normalized by the estimator):

* ``encode``: the shared image encoder ``f_psi`` on each camera, the low-dim path on the
  concatenated state/proprioception (with ``relative_obs``, and the normalized differences it
  names, from a fixed linear map of the spec: :func:`camp.data.flat.relative_obs_affine`).
* head condition ``c_t = concat(obs features of o_{t-n+1} .. o_t, context)``: every camera and
  the low-dim parts of the last ``n_obs_steps`` observations, and what a subclass adds (CAMP's
  memory code, :mod:`camp.policies.camp.modeling`).

A subclass builds its parts between the encoders and the head in :meth:`_build_context` (in that
order, so that a seed initialises the shared parts the same way in every method) and returns
how much they add to the condition.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from camp.nn.diffusion import DiffusionHead
from camp.nn.encoders import LowDimEncoder, image_encoder_for


class DiffusionNetwork(nn.Module):
    """All trainable parts of a diffusion-head policy.

    Parameters
    ----------
    cfg
        Resolved hyperparameters (see :mod:`camp.policies.dp.configuration`), with
        ``n_obs_steps``.
    spec
        What the data look like: ``lowdim_dim``, ``image_keys``, ``image_shapes`` (C, H, W per
        key), ``action_dim``.

    Attributes
    ----------
    memory
        None: Diffusion Policy has no memory (CAMP's network keeps its memory here).
    """

    def __init__(self, cfg: dict[str, Any], spec: dict[str, Any]) -> None:
        super().__init__()
        self.cfg, self.spec = cfg, spec
        self.image_keys = list(spec["image_keys"])
        self.n_obs_steps = int(cfg["n_obs_steps"])
        self.image_encoder = image_encoder_for(spec, cfg)
        affine = spec.get("relative_obs_affine")  # relative_obs: differences appended
        extra = 0
        if affine is not None:
            self.register_buffer("relative_weight", torch.tensor(affine["weight"],
                                                                 dtype=torch.float32),
                                 persistent=False)  # rebuilt from the spec, never saved
            self.register_buffer("relative_bias", torch.tensor(affine["bias"],
                                                               dtype=torch.float32),
                                 persistent=False)
            extra = len(affine["bias"])
        self.has_relative_obs = affine is not None
        self.lowdim = LowDimEncoder(int(spec["lowdim_dim"]) + extra, cfg["lowdim_encoder"],
                                    cfg["lowdim_feature_dim"])
        self.image_feature_dim = cfg["image_feature_dim"] if self.image_keys else 0
        self.obs_feature_dim = len(self.image_keys) * self.image_feature_dim + \
            self.lowdim.feature_dim
        self.memory = None
        cond_dim = self.n_obs_steps * self.obs_feature_dim + self._build_context(cfg, spec)
        self.head = DiffusionHead(int(spec["action_dim"]), self._chunk_length(cfg), cond_dim,
                                  cfg["down_dims"], cfg["step_embed_dim"], cfg["kernel_size"],
                                  cfg["n_groups"], cfg["num_train_timesteps"],
                                  cfg["num_inference_steps"],
                                  cfg["ddim_spacing"], cfg["prediction_type"])

    def _build_context(self, cfg: dict[str, Any], spec: dict[str, Any]) -> int:
        """Build the parts between the encoders and the head; returns the size of what they
        add to the head's condition (nothing here)."""
        return 0

    def _chunk_length(self, cfg: dict[str, Any]) -> int:
        """Actions the head denoises at once: the ``horizon`` future ones (PTP adds the past)."""
        return int(cfg["horizon"])

    # --- parameter groups (for freezing and learning rates) ---------------------------------
    def encoder_parameters(self) -> list[nn.Parameter]:
        """The shared observation encoders."""
        out = list(self.lowdim.parameters())
        if self.image_encoder is not None:
            out += list(self.image_encoder.parameters())
        return out

    def head_parameters(self) -> list[nn.Parameter]:
        """What the action loss trains besides the encoders (and a memory)."""
        return list(self.head.parameters())

    # --- forward pieces -------------------------------------------------------------------------
    def encode(self, lowdim: torch.Tensor, images: dict[str, torch.Tensor],
               generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Features per part: ``"lowdim"`` and one entry per camera given (all ``(N, F)``)."""
        if self.has_relative_obs:
            lowdim = torch.cat([lowdim, lowdim @ self.relative_weight + self.relative_bias], -1)
        out = {"lowdim": self.lowdim(lowdim)}
        for key, img in images.items():
            out[key] = self.image_encoder(img, generator)
        return out

    def obs_features(self, enc: dict[str, torch.Tensor]) -> torch.Tensor:
        """Head features of one observation step: every camera, then the low-dim part."""
        return torch.cat([enc[k] for k in self.image_keys] + [enc["lowdim"]], dim=-1)

    def condition(self, obs_feats: torch.Tensor, context: torch.Tensor | None) -> torch.Tensor:
        """Head condition from ``(N, n_obs_steps, F)`` features and a context ``(N, C)``."""
        parts = [obs_feats.flatten(1)]
        if context is not None:
            parts.append(context)
        return torch.cat(parts, dim=-1)
