"""CAMP's configuration: its memory's parameters and presets, on top of the diffusion head's.

The presets are the head's (:mod:`camp.policies.dp.configuration`) plus the memory's:

``smoke``
    A small memory (d_h 32, K 16, K_q 32, d_m 16) and 60 pretraining steps.
``cpu``
    The paper's memory sizes (d_h 64, K 32, d_m 32, K_q 128, 16 episodes per pretraining batch),
    3000 pretraining steps at a larger learning rate than the paper's.
``paper``
    The paper's appendix table: d_h 64, K 32, d_m 32, batch 16 episodes for memory
    pretraining, K_q 128, beta 0.25, alpha 0.1. The paper gives no pretraining step count, no
    gamma, lambda_cons or N_warm; the values here are our choice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from camp.nn.memory import TARGETS
from camp.policies.dp.configuration import PRESETS as HEAD_PRESETS

SCHEDULES = ("staged", "joint", "freeze", "finetune")

_MEMORY: dict[str, Any] = {
    "hidden_dim": 64, "num_layers": 2, "recon_target": "dct", "num_coefficients": 32,
    "memory_window": None, "gamma": 1.0, "lambda_cons": 1.0, "cons_offsets": (1, 2, 4, 8),
    "vq": True, "codebook_size": 128, "commitment": 0.25, "code_dim": 32, "code_norm": False,
    "code_dropout": 0.0, "rec_weight": 0.0,
    "memory_image_keys": None, "schedule": "staged", "pretrain_steps": 20000,
    "pretrain_lr": 1e-4, "alpha": 0.1, "memory_batch_size": 16,
}

MEMORY_PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(_MEMORY),
    "cpu": {**_MEMORY, "pretrain_steps": 3000, "pretrain_lr": 1e-3},
    "smoke": {**_MEMORY, "hidden_dim": 32, "num_coefficients": 16, "codebook_size": 32,
              "code_dim": 16, "pretrain_steps": 60, "pretrain_lr": 3e-3,
              "memory_batch_size": 8},
}

# memory settings that checkpoints of earlier camps lack, with the value they were trained with
MEMORY_LEGACY_DEFAULTS: dict[str, Any] = {"code_norm": False, "code_dropout": 0.0,
                                          "rec_weight": 0.0}

PRESETS: dict[str, dict[str, Any]] = {name: {**HEAD_PRESETS[name], **MEMORY_PRESETS[name]}
                                      for name in HEAD_PRESETS}


@dataclass(eq=False, repr=False)
class MemoryParams:
    """CAMP's memory parameters (numpydoc in :class:`camp.CAMP`).

    Declared once here for CAMP; the Diffusion Policy baseline takes them too and ignores
    them, so that one setting (``--set``) applies to every method of a comparison.
    """

    use_memory: bool | None = None
    hidden_dim: int | None = None
    num_layers: int | None = None
    recon_target: str | None = None
    num_coefficients: int | None = None
    memory_window: int | None = None
    gamma: float | None = None
    lambda_cons: float | None = None
    cons_offsets: tuple | None = None
    vq: bool | None = None
    codebook_size: int | None = None
    commitment: float | None = None
    code_dim: int | None = None
    code_norm: bool | None = None
    code_dropout: float | None = None
    rec_weight: float | None = None
    memory_image_keys: list | None = None
    schedule: str | None = None
    pretrain_steps: int | None = None
    pretrain_lr: float | None = None
    alpha: float | None = None
    memory_batch_size: int | None = None


#: the names of the memory's parameters
MEMORY_PARAMS = tuple(MemoryParams.__dataclass_fields__)


def validate(cfg: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the setting when the memory's configuration cannot work."""
    if cfg["schedule"] not in SCHEDULES:
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {cfg['schedule']!r}")
    if cfg["recon_target"] not in TARGETS:
        raise ValueError(f"recon_target must be one of {TARGETS}, got {cfg['recon_target']!r}")
    if int(cfg["pretrain_steps"]) < 0:
        raise ValueError(f"pretrain_steps must be >= 0, got {cfg['pretrain_steps']}")
    if not 0.0 <= float(cfg["code_dropout"]) < 1.0:
        raise ValueError(f"code_dropout is a probability in [0, 1), got {cfg['code_dropout']}")
    if float(cfg["rec_weight"]) < 0.0:
        raise ValueError(f"rec_weight weighs a loss and must be >= 0, got {cfg['rec_weight']}")
