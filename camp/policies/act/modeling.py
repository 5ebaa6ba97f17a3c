"""ACT's network: a conditional VAE whose decoder is a transformer encoder-decoder.

* CVAE encoder (training only): a transformer encoder over ``[CLS, state, a_t .. a_{t+H-1}]``
  (fixed sinusoidal positions; padded actions past the episode end masked out); the CLS output
  gives the mean and log-variance of the style variable ``z`` (``latent_dim``).
* Encoder: a transformer encoder over ``[z, state, image tokens]``: ``z`` and the low-dim
  state (normalized, concatenated parts) projected to ``dim_model`` with learned positions; each
  camera's ResNet-18 feature map projected by a 1x1 convolution, one token per cell, with 2D
  sinusoidal positions (the cameras share the trunk).
* Decoder: ``horizon`` learned queries cross-attend to the encoder's output; a linear head
  gives the normalized action chunk.

At inference ``z = 0`` (the prior's mean), so the policy is deterministic. The positional
embeddings are added once to the inputs (PyTorch's transformer layers), not to the queries and
keys of every layer as in the reference (DETR's layers); post-norm layers with ReLU, as there.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from camp.nn.encoders import ResNet18Encoder


def sinusoid_1d(n: int, dim: int) -> torch.Tensor:
    """``(n, dim)`` transformer sinusoidal position embeddings."""
    pos = torch.arange(n, dtype=torch.float32)[:, None]
    i = torch.arange(dim, dtype=torch.float32)[None, :]
    angle = pos / torch.pow(10000.0, 2 * torch.div(i, 2, rounding_mode="floor") / dim)
    return torch.where(i.long() % 2 == 0, torch.sin(angle), torch.cos(angle))


def sinusoid_2d(h: int, w: int, dim: int) -> torch.Tensor:
    """``(h * w, dim)`` positions of a feature map: half the channels encode the row, half the
    column (DETR's sine embedding, normalized to the map's extent)."""
    half = dim // 2
    ys = torch.arange(h, dtype=torch.float32) / max(h, 1) * 2 * math.pi
    xs = torch.arange(w, dtype=torch.float32) / max(w, 1) * 2 * math.pi
    freq = torch.pow(10000.0, 2 * torch.div(torch.arange(half), 2, rounding_mode="floor") / half)

    def enc(v: torch.Tensor) -> torch.Tensor:
        a = v[:, None] / freq[None, :]
        return torch.where(torch.arange(half)[None] % 2 == 0, torch.sin(a), torch.cos(a))

    ey, ex = enc(ys), enc(xs)  # (h, half), (w, half)
    grid = torch.cat([ey[:, None].expand(h, w, half), ex[None].expand(h, w, half)], dim=-1)
    out = grid.reshape(h * w, 2 * half)
    return torch.nn.functional.pad(out, (0, dim - 2 * half))


def _encoder(cfg: dict[str, Any], layers: int) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(cfg["dim_model"], cfg["n_heads"], cfg["dim_feedforward"],
                                       cfg["dropout"], activation="relu", batch_first=True)
    return nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)


class ACTNetwork(nn.Module):
    """All trainable parts of ACT.

    Parameters
    ----------
    cfg
        Resolved hyperparameters (see :mod:`camp.policies.act.configuration`).
    spec
        What the data look like: ``lowdim_dim``, ``image_keys``, ``image_shapes``,
        ``action_dim``.
    """

    def __init__(self, cfg: dict[str, Any], spec: dict[str, Any]) -> None:
        super().__init__()
        d, act_dim, horizon = int(cfg["dim_model"]), int(spec["action_dim"]), int(cfg["horizon"])
        self.image_keys = list(spec["image_keys"])
        self.lowdim_dim = int(spec["lowdim_dim"])
        self.backbone = self.image_proj = None
        if self.image_keys:
            channels = {spec["image_shapes"][k][0] for k in self.image_keys}
            if len(channels) != 1:
                raise ValueError(f"the shared image trunk needs the same number of channels in "
                                 f"every camera, got {channels}")
            self.backbone = ResNet18Encoder(channels.pop(), width=cfg["encoder_width"],
                                            crop=cfg["image_crop"], keypoints=False,
                                            size=cfg.get("image_size"))
            self.image_proj = nn.Conv2d(self.backbone.out_channels, d, 1)
        n_state = 1 if self.lowdim_dim else 0
        self.state_proj = nn.Linear(self.lowdim_dim, d) if n_state else None
        # CVAE encoder
        self.vae_cls = nn.Parameter(torch.zeros(1, d))
        self.vae_state_proj = nn.Linear(self.lowdim_dim, d) if n_state else None
        self.vae_action_proj = nn.Linear(act_dim, d)
        self.vae_encoder = _encoder(cfg, int(cfg["n_vae_encoder_layers"]))
        self.vae_latent = nn.Linear(d, 2 * int(cfg["latent_dim"]))
        self.register_buffer("vae_pos", sinusoid_1d(1 + n_state + horizon, d), persistent=False)
        # encoder-decoder
        self.latent_proj = nn.Linear(int(cfg["latent_dim"]), d)
        self.token_pos = nn.Parameter(torch.randn(1 + n_state, d) * 0.02)
        self.encoder = _encoder(cfg, int(cfg["n_encoder_layers"]))
        layer = nn.TransformerDecoderLayer(d, cfg["n_heads"], cfg["dim_feedforward"],
                                           cfg["dropout"], activation="relu", batch_first=True)
        self.decoder = nn.TransformerDecoder(layer, int(cfg["n_decoder_layers"]))
        self.query_pos = nn.Parameter(torch.randn(horizon, d) * 0.02)
        self.action_head = nn.Linear(d, act_dim)
        self.latent_dim, self.horizon = int(cfg["latent_dim"]), horizon

    def backbone_parameters(self) -> list[nn.Parameter]:
        """The image trunk's parameters (their own learning rate, ``lr_backbone``)."""
        return [] if self.backbone is None else list(self.backbone.parameters())

    def latent(self, lowdim: torch.Tensor, actions: torch.Tensor, pad: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """The CVAE posterior ``(mu, logvar)``, each ``(B, latent_dim)``, of normalized action
        chunks ``(B, H, A)`` whose slots ``pad (B, H)`` lie past the episode end."""
        b = actions.shape[0]
        tokens = [self.vae_cls[None].expand(b, 1, -1)]
        if self.vae_state_proj is not None:
            tokens.append(self.vae_state_proj(lowdim)[:, None])
        tokens.append(self.vae_action_proj(actions))
        x = torch.cat(tokens, dim=1) + self.vae_pos[None]
        head = torch.zeros(b, x.shape[1] - actions.shape[1], dtype=torch.bool, device=x.device)
        out = self.vae_encoder(x, src_key_padding_mask=torch.cat([head, pad], dim=1))
        mu, logvar = self.vae_latent(out[:, 0]).chunk(2, dim=-1)
        return mu, logvar

    def forward(self, lowdim: torch.Tensor, images: dict[str, torch.Tensor], z: torch.Tensor,
                generator: torch.Generator | None = None) -> torch.Tensor:
        """Normalized action chunks ``(B, H, A)`` from normalized low-dim ``(B, D)``, ``uint8``
        images ``(B, C, H, W)`` per camera and the style variable ``z (B, latent_dim)``."""
        tokens = [(self.latent_proj(z) + self.token_pos[0])[:, None]]
        if self.state_proj is not None:
            tokens.append((self.state_proj(lowdim) + self.token_pos[1])[:, None])
        for key in self.image_keys:
            fmap = self.image_proj(self.backbone.feature_map(images[key], generator))
            _, d, h, w = fmap.shape
            pos = sinusoid_2d(h, w, d).to(fmap)
            tokens.append(fmap.flatten(2).transpose(1, 2) + pos[None])
        memory = self.encoder(torch.cat(tokens, dim=1))
        queries = self.query_pos[None].expand(memory.shape[0], -1, -1)
        return self.action_head(self.decoder(queries, memory))
