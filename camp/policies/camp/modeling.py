"""CAMP's network: Diffusion Policy's encoders and head, with the action memory between them.

Data flow (``o`` raw observations, normalized by the estimator), on top of
:class:`camp.policies.dp.modeling.DiffusionNetwork`:

* memory input at step ``t``: ``concat(f(o^mem_t), p_t, a_t)``, where ``o^mem`` are the
  memory's cameras (the third-person view; never the wrist view) and ``a_t`` the normalized
  action; :class:`camp.nn.memory.ActionMemory` shifts it so that ``h_t`` sees steps ``< t`` only.
* memory code ``m_t = g_xi(VQ(h_t))`` (or ``g_xi(h_t)`` without VQ).
* head condition ``c_t = concat(obs features of o_{t-n+1} .. o_t, m_t)``.

The ablations are switches of this one network (``vq``, ``recon_target``); ``use_memory=False``
leaves Diffusion Policy's network.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from camp.nn.memory import ActionMemory, TrajectoryBasis, past_windows
from camp.nn.vq import VectorQuantizer
from camp.policies.dp.modeling import DiffusionNetwork


class CAMPNetwork(DiffusionNetwork):
    """All trainable parts of CAMP.

    Parameters
    ----------
    cfg
        Resolved hyperparameters (see :mod:`camp.policies.camp.configuration`), with
        ``use_memory`` and ``n_obs_steps``.
    spec
        As for :class:`DiffusionNetwork`, plus ``memory_image_keys``, ``target_dims`` (the
        action dims that vary) and ``window`` (L).
    """

    def _build_context(self, cfg: dict[str, Any], spec: dict[str, Any]) -> int:
        self.memory_image_keys = list(spec["memory_image_keys"])
        self.use_memory = bool(cfg["use_memory"])
        self.vq = self.code = None
        self.register_buffer("target_dims", torch.as_tensor(spec["target_dims"], dtype=torch.long))
        if not self.use_memory:
            return 0
        act_dim = int(spec["action_dim"])
        mem_in = len(self.memory_image_keys) * self.image_feature_dim + \
            self.lowdim.feature_dim + act_dim
        basis = TrajectoryBasis(cfg["recon_target"], int(spec["window"]),
                                int(cfg["num_coefficients"]), float(cfg["gamma"]))
        self.memory = ActionMemory(mem_in, cfg["hidden_dim"], cfg["num_layers"], basis,
                                   len(spec["target_dims"]))
        if cfg["vq"]:
            self.vq = VectorQuantizer(cfg["codebook_size"], cfg["hidden_dim"], cfg["commitment"])
        self.code = nn.Sequential(nn.Linear(cfg["hidden_dim"], cfg["hidden_dim"]), nn.Mish(),
                                  nn.Linear(cfg["hidden_dim"], cfg["code_dim"]))
        if cfg["code_norm"]:
            # the code's scale is set by the LSTM's (tanh-bounded, small) states; normalised,
            # the head's FiLM layers see it at the scale of the observation features
            self.code.append(nn.LayerNorm(cfg["code_dim"]))
        return int(cfg["code_dim"])

    # --- parameter groups (for freezing and learning rates) ---------------------------------
    def memory_parameters(self) -> list[nn.Parameter]:
        """The memory's recurrent part (LSTM and start token): frozen in warm-up, lr * alpha."""
        if self.memory is None:
            return []
        return list(self.memory.lstm.parameters()) + [self.memory.start_token]

    def readout_parameters(self) -> list[nn.Parameter]:
        return [] if self.memory is None else list(self.memory.readout.parameters())

    def head_parameters(self) -> list[nn.Parameter]:
        """What the action loss trains besides the memory and encoders: head, code MLP, codebook."""
        out = super().head_parameters()
        if self.code is not None:
            out += list(self.code.parameters())
        if self.vq is not None:
            out += list(self.vq.parameters())
        return out

    # --- forward pieces -------------------------------------------------------------------------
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

    def memory_targets(self, actions: torch.Tensor) -> torch.Tensor | None:
        """Reconstruction targets of one episode's normalized actions ``(T, A)``: the basis
        coefficients of each step's past window, ``(T, n_coef, d_a')`` (None without memory)."""
        if self.memory is None:
            return None
        basis = self.memory.basis
        windows = past_windows(actions[:, self.target_dims.cpu()], basis.window)
        return basis.coefficients(windows.to(basis.basis.device)).cpu()
