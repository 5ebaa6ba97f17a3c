"""Hyperparameter presets of the diffusion-head policies: observation encoders, head, training.

Diffusion Policy uses these as they are; CAMP (:mod:`camp.policies.camp.configuration`) adds its
memory's to them, so that both methods run the same head at the same budget. A preset is a full
set of defaults; every estimator parameter left at ``None`` takes the preset's value, and an
explicit parameter overrides it (``DiffusionPolicy(preset="cpu", finetune_steps=500)``).

``smoke``
    Seconds on a laptop core: tiny networks and a few dozen steps. For tests and the README's
    end-to-end run; it learns only the simplest tasks.
``cpu``
    A budget for 2 CPU cores, under an hour per model on low-dimensional observations (one
    thread: DP ~22 min, CAMP ~30 min on Multi-Goals): a U-Net of ~1.3M parameters instead of
    ~65M (``(32, 64, 128)``: a 16-step DDIM chunk in ~25 ms at batch 1 on one core;
    ``spec/platform.md``), head batches of 64 instead of 256 for 3x the steps in a little more
    time (a step costs 40 ms at 64 and 110 ms at 256 on one thread; Multi-Goals CAMP, 200
    demos: 26% after 8k steps at 256, 36% after 24k at 64), and larger learning rates than the
    paper. The head predicts the clean chunk (``prediction_type="sample"``), not the noise:
    at this budget that took Multi-Goals from CAMP 10% / DP 15% (two training seeds) to 41% /
    35% (three, 150 episodes each), Block-Swap CAMP from 1% to 10% and Probe-Insert CAMP from
    7% to 26%, kept Push-T at its level (DP 90 against 94%; CAMP 88) and left Probe-Insert DP
    where it was (8%)
    (``docs/results/learning_curves``). Tables made before 2026-12-24 used the noise target;
    their checkpoints load and compare as that (``LEGACY_DEFAULTS``).
``paper``
    The paper's hyperparameters (its appendix table): H 8, DDPM 100 / DDIM 16, EMA power 0.75,
    batch 256, AdamW lr 1e-4, weight decay 1e-6, cosine schedule; Diffusion Policy's U-Net
    ``(256, 512, 1024)`` and ResNet-18 with random crops. The paper gives no step counts or
    n_action_steps; the values here are our choice.

Head steps: ``warmup_steps + finetune_steps`` (CAMP's frozen warm-up and its finetuning; DP
trains its head for the same number of steps).
"""

from __future__ import annotations

from typing import Any

_COMMON: dict[str, Any] = {
    # observations
    "lowdim_encoder": "identity", "lowdim_feature_dim": 64, "image_feature_dim": 64,
    "encoder_width": 64, "num_keypoints": 32, "image_crop": 1.0,
    "image_size": None,
    # training-time Gaussian noise on low-dim parts the head sees, {part: std in normalized
    # units}; None: none
    "obs_noise": None,
    # the chunk's leading action dims relative to these observation columns ("proprio[0:3]":
    # TCP target minus TCP now); None: absolute chunks
    "relative_actions": None,
    # extra head inputs: observation columns minus others ({"state[0:3]": "proprio[0:3]"}: a
    # cube's position minus the TCP's), normalized; None: none
    "relative_obs": None,
    # head
    "horizon": 8, "n_action_steps": 8, "down_dims": (256, 512, 1024), "step_embed_dim": 128,
    "kernel_size": 5, "n_groups": 8, "num_train_timesteps": 100, "num_inference_steps": 16,
    "ddim_spacing": "leading", "prediction_type": "epsilon", "adam_betas": (0.9, 0.999),
    # optimisation
    "warmup_steps": 20000, "finetune_steps": 80000, "lr": 1e-4, "weight_decay": 1e-6,
    "batch_size": 256, "lr_warmup_steps": 500, "ema_power": 0.75, "log_every": 100,
}

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {**_COMMON, "image_crop": 0.9},
    "cpu": {**_COMMON,
            "down_dims": (32, 64, 128), "step_embed_dim": 64, "encoder_width": 32,
            "warmup_steps": 12000, "finetune_steps": 12000, "batch_size": 64, "lr": 3e-4,
            "lr_warmup_steps": 200, "log_every": 50, "prediction_type": "sample"},
    "smoke": {**_COMMON,
              "lowdim_feature_dim": 16, "image_feature_dim": 16, "encoder_width": 8,
              "num_keypoints": 8, "horizon": 4, "n_action_steps": 4, "down_dims": (32, 64),
              "step_embed_dim": 32, "warmup_steps": 40, "finetune_steps": 40, "lr": 1e-3,
              "batch_size": 64, "lr_warmup_steps": 10, "log_every": 10},
}


# head settings that checkpoints of earlier camps lack, with the value they were trained with
# (a preset's default may have changed since: ``prediction_type`` was "epsilon" everywhere)
LEGACY_DEFAULTS: dict[str, Any] = {"ddim_spacing": "leading", "prediction_type": "epsilon",
                                   "adam_betas": (0.9, 0.999)}


def head_steps(cfg: dict[str, Any]) -> int:
    """The head's training steps: ``warmup_steps + finetune_steps``."""
    return int(cfg["warmup_steps"]) + int(cfg["finetune_steps"])


def validate(cfg: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the setting when the head's configuration cannot work."""
    if not 1 <= cfg["n_action_steps"] <= cfg["horizon"]:
        raise ValueError(f"n_action_steps must be in [1, horizon={cfg['horizon']}], got "
                         f"{cfg['n_action_steps']}")
    if cfg["n_obs_steps"] < 1:
        raise ValueError(f"n_obs_steps must be >= 1, got {cfg['n_obs_steps']}")
    noise = cfg.get("obs_noise")
    if noise is not None:
        if not isinstance(noise, dict) or not all(
                isinstance(v, (int, float)) and v >= 0 for v in noise.values()):
            raise ValueError(f"obs_noise must map observation parts to a std >= 0 (normalized "
                             f"units), e.g. {{'proprio': 0.1}}; got {noise!r}")
    rel = cfg.get("relative_actions")
    if rel is not None and not isinstance(rel, str):
        raise ValueError(f"relative_actions must name observation columns, e.g. "
                         f"'proprio[0:3]' (the TCP position), or be None; got {rel!r}")
    pairs = cfg.get("relative_obs")
    if pairs is not None and not (isinstance(pairs, dict) and pairs and all(
            isinstance(k, str) and isinstance(v, str) for k, v in pairs.items())):
        raise ValueError(f"relative_obs must map observation columns to the columns they are "
                         f"taken relative to, e.g. {{'state[0:3]': 'proprio[0:3]'}}, or be "
                         f"None; got {pairs!r}")
    for k in ("warmup_steps", "finetune_steps"):
        if int(cfg[k]) < 0:
            raise ValueError(f"{k} must be >= 0, got {cfg[k]}")
    if head_steps(cfg) < 1:
        raise ValueError("warmup_steps + finetune_steps must be >= 1 (the head must train)")
