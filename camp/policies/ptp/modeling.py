"""PTP's network: Diffusion Policy's, with a head that denoises the past actions too.

The chunk the head denoises at step ``t`` holds ``P = n_obs_steps - 1`` past actions
``a_{t-P} .. a_{t-1}`` (the actions of the observation window, edge-padded with ``a_0`` before
the start, as the observations are) and the ``horizon`` future ones ``a_t .. a_{t+H-1}``. With
``past_action_input`` the executed past actions, zeroed before the episode start, and a flag per
slot for "this slot is in the episode" join the condition.
"""

from __future__ import annotations

from typing import Any

import torch

from camp.policies.dp.modeling import DiffusionNetwork


class PTPNetwork(DiffusionNetwork):
    """All trainable parts of PTP (parameters as :class:`DiffusionNetwork`)."""

    def _build_context(self, cfg: dict[str, Any], spec: dict[str, Any]) -> int:
        self.past_steps = int(cfg["n_obs_steps"]) - 1
        if not cfg["past_action_input"]:
            return 0
        return self.past_steps * (int(spec["action_dim"]) + 1)

    def _chunk_length(self, cfg: dict[str, Any]) -> int:
        return int(cfg["n_obs_steps"]) - 1 + int(cfg["horizon"])

    def past_valid(self, t: torch.Tensor) -> torch.Tensor:
        """``(N, P)`` bools: which past slots of steps ``t`` (time in the episode) are in the
        episode (slot ``j`` holds ``a_{t-P+j}``)."""
        j = torch.arange(self.past_steps, device=t.device)
        return (t[:, None] - self.past_steps + j[None, :]) >= 0

    def past_context(self, past: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """The condition's past-action part: normalized past actions ``(N, P, A)``, zeroed
        where ``valid`` is false, and the flags."""
        v = valid.to(past.dtype)
        return torch.cat([(past * v[..., None]).flatten(1), v], dim=-1)
