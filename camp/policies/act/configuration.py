"""ACT's presets.

``paper``
    The CAMP paper's ACT baseline and ACT's reference implementation: chunk ``H = 100`` executed
    whole, KL weight 10, AdamW lr 1e-5 (backbone too), weight decay 1e-4, batch 256; a
    transformer of width 512 with 8 heads and 3200-wide feed-forward layers, 4 encoder layers,
    1 decoder layer (the reference builds 7 but uses the first only), a 4-layer CVAE encoder,
    latent 32, dropout 0.1; a ResNet-18 trunk for images; 100k steps. Temporal ensembling
    (``temporal_ensemble_coeff=0.01, n_action_steps=1``) is ACT's optional inference mode.
    The reference's ImageNet-pretrained ResNet is not available here (no torchvision); the
    trunk trains from scratch.
``cpu``
    Sized for 2 CPU cores: width 128, 4 heads, feed-forward 512, the reference's 4 encoder
    layers, a 2-layer CVAE encoder, latent 32; chunk 16 of which 8 are executed (a plan every
    0.8 s at 10 Hz, as the diffusion policies' cpu preset: a 100-step chunk is 10 s of open loop
    on Memory-T-Bench); batch 64 at lr 1e-4 for 24k steps (the diffusion head's step budget).
``smoke``
    Seconds: a tiny transformer and 80 steps.
"""

from __future__ import annotations

from typing import Any

_PAPER: dict[str, Any] = {
    "horizon": 100, "n_action_steps": 100, "temporal_ensemble_coeff": None,
    "dim_model": 512, "n_heads": 8, "dim_feedforward": 3200, "n_encoder_layers": 4,
    "n_decoder_layers": 1, "n_vae_encoder_layers": 4, "latent_dim": 32, "dropout": 0.1,
    "kl_weight": 10.0, "encoder_width": 64, "image_crop": 1.0, "image_size": None,
    "steps": 100000, "lr": 1e-5, "lr_backbone": 1e-5, "weight_decay": 1e-4, "batch_size": 256,
    "grad_clip_norm": 10.0, "log_every": 100,
}

PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(_PAPER),
    "cpu": {**_PAPER, "horizon": 16, "n_action_steps": 8, "dim_model": 128, "n_heads": 4,
            "dim_feedforward": 512, "n_vae_encoder_layers": 2, "encoder_width": 32,
            "steps": 24000, "lr": 1e-4, "lr_backbone": 1e-4, "batch_size": 64, "log_every": 50},
    "smoke": {**_PAPER, "horizon": 4, "n_action_steps": 4, "dim_model": 32, "n_heads": 2,
              "dim_feedforward": 64, "n_encoder_layers": 1, "n_vae_encoder_layers": 1,
              "latent_dim": 8, "encoder_width": 8, "steps": 80, "lr": 1e-3, "lr_backbone": 1e-3,
              "batch_size": 64, "log_every": 10},
}


def validate(cfg: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the setting when ACT's configuration cannot work."""
    if not 1 <= cfg["n_action_steps"] <= cfg["horizon"]:
        raise ValueError(f"n_action_steps must be in [1, horizon={cfg['horizon']}], got "
                         f"{cfg['n_action_steps']}")
    if cfg["temporal_ensemble_coeff"] is not None and cfg["n_action_steps"] != 1:
        raise ValueError("temporal ensembling queries the policy at every step: set "
                         "n_action_steps=1 with temporal_ensemble_coeff")
    if cfg["dim_model"] % cfg["n_heads"]:
        raise ValueError(f"dim_model ({cfg['dim_model']}) must be a multiple of n_heads "
                         f"({cfg['n_heads']})")
    if int(cfg["steps"]) < 1:
        raise ValueError(f"steps must be >= 1, got {cfg['steps']}")
