"""The policy network: encoders, memory, quantizer, memory code and diffusion head in one module.

One :class:`PolicyNetwork` serves CAMP, its ablations and the memoryless Diffusion Policy: the
configuration switches parts on and off (``use_memory``, ``vq``, ``recon_target``) and sets the
observation history (``n_obs_steps``).

Data flow (``o`` raw observations, normalized by the estimator):

* ``encode``: the shared image encoder ``f_psi`` on each camera, the low-dim path on the
  concatenated state/proprioception.
* memory input at step ``t``: ``concat(f(o^mem_t), p_t, a_t)``, where ``o^mem`` are the
  memory's cameras (the third-person view; never the wrist view) and ``a_t`` the normalized
  action; :class:`camp.memory.ActionMemory` shifts it so that ``h_t`` sees steps ``< t`` only.
* memory code ``m_t = g_xi(VQ(h_t))`` (or ``g_xi(h_t)`` without VQ).
* head condition ``c_t = concat(obs features of o_{t-n+1} .. o_t, m_t)``: every camera,
  low-dim parts, and the memory code.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from camp.diffusion import DiffusionHead
from camp.encoders import LowDimEncoder, ResNet18Encoder
from camp.memory import ActionMemory, TrajectoryBasis
from camp.vq import VectorQuantizer


class PolicyNetwork(nn.Module):
    """All trainable parts of a policy.

    Parameters
    ----------
    cfg
        Resolved hyperparameters (see :mod:`camp.presets`), plus ``use_memory`` and
        ``n_obs_steps``.
    spec
        What the data look like: ``lowdim_dim``, ``image_keys``, ``image_shapes`` (C, H, W per
        key), ``memory_image_keys``, ``action_dim``, ``target_dims`` (varying action dims) and
        ``window`` (L).
    """

    def __init__(self, cfg: dict[str, Any], spec: dict[str, Any]) -> None:
        super().__init__()
        self.cfg, self.spec = cfg, spec
        self.image_keys = list(spec["image_keys"])
        self.memory_image_keys = list(spec["memory_image_keys"])
        self.use_memory = bool(cfg["use_memory"])
        self.n_obs_steps = int(cfg["n_obs_steps"])
        act_dim = int(spec["action_dim"])
        self.image_encoder = None
        if self.image_keys:
            channels = {spec["image_shapes"][k][0] for k in self.image_keys}
            if len(channels) != 1:
                raise ValueError(f"the shared image encoder needs the same number of channels in "
                                 f"every camera, got {channels}")
            self.image_encoder = ResNet18Encoder(channels.pop(), cfg["image_feature_dim"],
                                                 cfg["encoder_width"], cfg["num_keypoints"],
                                                 cfg["image_crop"])
        self.lowdim = LowDimEncoder(int(spec["lowdim_dim"]), cfg["lowdim_encoder"],
                                    cfg["lowdim_feature_dim"])
        img_dim = cfg["image_feature_dim"] if self.image_keys else 0
        self.obs_feature_dim = len(self.image_keys) * img_dim + self.lowdim.feature_dim
        cond_dim = self.n_obs_steps * self.obs_feature_dim
        self.memory = self.vq = self.code = None
        if self.use_memory:
            mem_in = len(self.memory_image_keys) * img_dim + self.lowdim.feature_dim + act_dim
            basis = TrajectoryBasis(cfg["recon_target"], int(spec["window"]),
                                    int(cfg["num_coefficients"]), float(cfg["gamma"]))
            self.memory = ActionMemory(mem_in, cfg["hidden_dim"], cfg["num_layers"], basis,
                                       len(spec["target_dims"]))
            if cfg["vq"]:
                self.vq = VectorQuantizer(cfg["codebook_size"], cfg["hidden_dim"],
                                          cfg["commitment"])
            self.code = nn.Sequential(nn.Linear(cfg["hidden_dim"], cfg["hidden_dim"]), nn.Mish(),
                                      nn.Linear(cfg["hidden_dim"], cfg["code_dim"]))
            if cfg.get("code_norm", False):  # absent in checkpoints from before the switch
                # the code's scale is set by the LSTM's (tanh-bounded, small) states; normalised,
                # the head's FiLM layers see it at the scale of the observation features
                self.code.append(nn.LayerNorm(cfg["code_dim"]))
            cond_dim += cfg["code_dim"]
        self.head = DiffusionHead(act_dim, cfg["horizon"], cond_dim, cfg["down_dims"],
                                  cfg["step_embed_dim"], cfg["kernel_size"], cfg["n_groups"],
                                  cfg["num_train_timesteps"], cfg["num_inference_steps"])
        self.register_buffer("target_dims", torch.as_tensor(spec["target_dims"], dtype=torch.long))

    # --- parameter groups (for freezing and learning rates) ---------------------------------
    def memory_parameters(self) -> list[nn.Parameter]:
        """The memory's recurrent part (LSTM and start token): frozen in warm-up, lr * alpha."""
        if self.memory is None:
            return []
        return list(self.memory.lstm.parameters()) + [self.memory.start_token]

    def encoder_parameters(self) -> list[nn.Parameter]:
        """The shared observation encoders (the memory's input path)."""
        out = list(self.lowdim.parameters())
        if self.image_encoder is not None:
            out += list(self.image_encoder.parameters())
        return out

    def readout_parameters(self) -> list[nn.Parameter]:
        return [] if self.memory is None else list(self.memory.readout.parameters())

    def head_parameters(self) -> list[nn.Parameter]:
        """What the action loss trains besides the memory and encoders: head, code MLP, codebook."""
        out = list(self.head.parameters())
        if self.code is not None:
            out += list(self.code.parameters())
        if self.vq is not None:
            out += list(self.vq.parameters())
        return out

    # --- forward pieces -------------------------------------------------------------------------
    def encode(self, lowdim: torch.Tensor, images: dict[str, torch.Tensor],
               generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Features per part: ``"lowdim"`` and one entry per camera given (all ``(N, F)``)."""
        out = {"lowdim": self.lowdim(lowdim)}
        for key, img in images.items():
            out[key] = self.image_encoder(img, generator)
        return out

    def obs_features(self, enc: dict[str, torch.Tensor]) -> torch.Tensor:
        """Head features of one observation step: every camera, then the low-dim part."""
        return torch.cat([enc[k] for k in self.image_keys] + [enc["lowdim"]], dim=-1)

    def memory_input(self, enc: dict[str, torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
        """``concat(f(o^mem), p, a)`` for the memory's step input."""
        return torch.cat([enc[k] for k in self.memory_image_keys] + [enc["lowdim"], actions],
                         dim=-1)

    def memory_code(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """``m = g_xi(VQ(h))``; returns ``(m, vq_loss, code indices or None)``."""
        if self.vq is None:
            return self.code(h), h.new_zeros(()), None
        hq, loss, idx = self.vq(h)
        return self.code(hq), loss, idx

    def condition(self, obs_feats: torch.Tensor, code: torch.Tensor | None) -> torch.Tensor:
        """Head condition from ``(N, n_obs_steps, F)`` features and the memory code ``(N, d_m)``."""
        parts = [obs_feats.flatten(1)]
        if code is not None:
            parts.append(code)
        return torch.cat(parts, dim=-1)
