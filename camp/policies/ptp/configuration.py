"""PTP's configuration: the diffusion head's presets plus the past-action settings.

``HISTORY_STEPS`` (k = 17) is the observation history of PTP and of the history-conditioned DP
baseline (``--method dp-history``) at every preset: 16 past steps and the current one (1.6 s at
10 Hz). PTP's head then denoises 16 past and ``horizon`` future actions, 24 slots at the ``cpu``
and ``paper`` presets (the U-Net needs a multiple of 4) and 20 at ``smoke``.

``past_action_weight``
    Weight of the past slots in the denoising loss: ``(sum_future + w sum_past) / (H + w P)``
    per action dimension. 1 (the default) is PTP's loss, a plain mean over past and future
    slots; 0 trains the future only (the long-context DP that PTP is compared with in the
    paper, whose head still carries the past slots).
``past_action_input``
    Whether the executed past actions also join the head's condition (with a flag per slot
    that says whether it is before the episode start). Off by default: PTP's configurations
    keep the past actions out of the input (its paper finds that giving them without the past
    loss does not help), so that the policy learns to recover them from the observations.
``verify_samples``
    Test-time self-verification: sample this many chunks and keep the one whose past part is
    closest to the actions actually executed (1 = off).
"""

from __future__ import annotations

from typing import Any

from camp.policies.dp.configuration import PRESETS as HEAD_PRESETS

HISTORY_STEPS = 17

_PAST: dict[str, Any] = {"past_action_weight": 1.0, "past_action_input": False,
                         "verify_samples": 1}

PRESETS: dict[str, dict[str, Any]] = {name: {**preset, **_PAST}
                                      for name, preset in HEAD_PRESETS.items()}


def validate(cfg: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the setting when PTP's configuration cannot work."""
    if float(cfg["past_action_weight"]) < 0:
        raise ValueError(f"past_action_weight must be >= 0, got {cfg['past_action_weight']}")
    if int(cfg["verify_samples"]) < 1:
        raise ValueError(f"verify_samples must be >= 1, got {cfg['verify_samples']}")
    if cfg["n_obs_steps"] < 2:
        raise ValueError(f"PTP needs a history (n_obs_steps >= 2), got {cfg['n_obs_steps']}")
    levels = 2 ** (len(cfg["down_dims"]) - 1)
    slots = cfg["n_obs_steps"] - 1 + cfg["horizon"]
    if slots % levels:
        raise ValueError(f"PTP's head denoises n_obs_steps - 1 + horizon = {slots} actions, "
                         f"which the U-Net with down_dims {cfg['down_dims']} needs to be a "
                         f"multiple of {levels}: change n_obs_steps or horizon")
