"""Hyperparameter presets of the CAMP / Diffusion Policy estimators.

A preset is a full set of defaults; every estimator parameter left at ``None`` takes the preset's
value, and an explicit parameter overrides it (``CAMP(preset="cpu", finetune_steps=500)``).

``smoke``
    Seconds on a laptop core: tiny networks and a few dozen steps. For tests and the README's
    end-to-end run; it learns only the simplest tasks.
``cpu``
    A budget for 2 CPU cores, under an hour per model on low-dimensional observations (one
    thread: DP ~22 min, CAMP ~30 min on Multi-Goals): the paper's memory sizes (d_h 64, K 32,
    d_m 32, K_q 128, H 8), a U-Net of ~1.3M parameters instead of ~65M (``(32, 64, 128)``: a
    16-step DDIM chunk in ~25 ms at batch 1 on one core; ``spec/platform.md``), head batches of
    64 instead of 256 for 3x the steps in a little more time (a step costs 40 ms at 64 and
    110 ms at 256 on one thread; Multi-Goals CAMP, 200 demos: 26% after 8k steps at 256, 36%
    after 24k at 64), and larger learning rates than the paper. At this budget the head barely
    uses the memory; 4x the head steps (``warmup_steps=48000, finetune_steps=48000``, ~100 min
    for CAMP) gave Multi-Goals CAMP 52% against DP 41% over two seeds
    (``docs/results/memory_t``).
``paper``
    The paper's hyperparameters (its appendix table): d_h 64, K 32, d_m 32, batch 16 episodes for
    memory pretraining, K_q 128, beta 0.25, H 8, DDPM 100 / DDIM 16, EMA power 0.75, batch 256,
    AdamW lr 1e-4, weight decay 1e-6, alpha 0.1, cosine schedule; Diffusion Policy's U-Net
    ``(256, 512, 1024)`` and ResNet-18 with random crops. The paper gives no step counts, no
    gamma, lambda_cons, N_warm or n_action_steps; the values here are our choice.
"""

from __future__ import annotations

from typing import Any

_COMMON: dict[str, Any] = {
    # memory
    "hidden_dim": 64, "num_layers": 2, "recon_target": "dct", "num_coefficients": 32,
    "memory_window": None, "gamma": 1.0, "lambda_cons": 1.0, "cons_offsets": (1, 2, 4, 8),
    "vq": True, "codebook_size": 128, "commitment": 0.25, "code_dim": 32, "code_norm": False,
    # observations
    "lowdim_encoder": "identity", "lowdim_feature_dim": 64, "image_feature_dim": 64,
    "encoder_width": 64, "num_keypoints": 32, "image_crop": 1.0, "memory_image_keys": None,
    # head
    "horizon": 8, "n_action_steps": 8, "down_dims": (256, 512, 1024), "step_embed_dim": 128,
    "kernel_size": 5, "n_groups": 8, "num_train_timesteps": 100, "num_inference_steps": 16,
    # optimisation
    "schedule": "staged", "pretrain_steps": 20000, "warmup_steps": 20000,
    "finetune_steps": 80000, "pretrain_lr": 1e-4, "lr": 1e-4, "weight_decay": 1e-6,
    "alpha": 0.1, "memory_batch_size": 16, "batch_size": 256, "lr_warmup_steps": 500,
    "ema_power": 0.75, "log_every": 100,
}

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {**_COMMON, "image_crop": 0.9},
    "cpu": {**_COMMON,
            "down_dims": (32, 64, 128), "step_embed_dim": 64, "encoder_width": 32,
            "pretrain_steps": 3000, "warmup_steps": 12000, "finetune_steps": 12000,
            "batch_size": 64, "pretrain_lr": 1e-3, "lr": 3e-4, "lr_warmup_steps": 200,
            "log_every": 50},
    "smoke": {**_COMMON,
              "hidden_dim": 32, "num_coefficients": 16, "codebook_size": 32, "code_dim": 16,
              "lowdim_feature_dim": 16, "image_feature_dim": 16, "encoder_width": 8,
              "num_keypoints": 8, "horizon": 4, "n_action_steps": 4, "down_dims": (32, 64),
              "step_embed_dim": 32, "pretrain_steps": 60, "warmup_steps": 40,
              "finetune_steps": 40, "pretrain_lr": 3e-3, "lr": 1e-3, "memory_batch_size": 8,
              "batch_size": 64, "lr_warmup_steps": 10, "log_every": 10},
}


def resolve(preset: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The preset's values, updated with the overrides that are not None."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {sorted(PRESETS)}")
    cfg = dict(PRESETS[preset])
    unknown = set(overrides) - set(cfg)
    if unknown:
        raise ValueError(f"unknown hyperparameters {sorted(unknown)}")
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    return cfg
