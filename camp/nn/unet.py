"""Diffusion Policy's ConditionalUnet1D: a 1D temporal U-Net over the action chunk with FiLM.

Architecture (Chi et al., 2023): the noisy chunk ``(B, H, A)`` is treated as an ``A``-channel
sequence of length ``H``; each level has two residual blocks (Conv1d -> GroupNorm -> Mish, twice)
whose first conv output is modulated by FiLM (per-channel scale and bias) computed from the
conditioning ``[diffusion-step embedding, global condition]``; levels are joined by stride-2
down/up-sampling and skip connections. The chunk length must be divisible by
``2 ** (len(down_dims) - 1)``.

The FiLM projection ``Linear(Mish(concat(t_emb, cond)))`` is split into a time part and a
condition part (``Linear_t(Mish(t_emb)) + Linear_c(Mish(cond))``, the same function since Mish is
elementwise). That lets sampling compute the condition part once per chunk and the time part
once for all DDIM steps (:meth:`ConditionalUnet1D.film_for_sampling`) instead of in every step,
which matters for batch-1 CPU inference, where per-op overhead dominates.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn


class SinusoidalEmbedding(nn.Module):
    """Transformer-style sinusoidal embedding of the diffusion step."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half) / max(half - 1, 1))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        arg = t.float()[:, None] * self.freqs[None, :]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class _ConvNormMish(nn.Module):
    def __init__(self, cin: int, cout: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(cin, cout, kernel, padding=kernel // 2)
        self.norm = nn.GroupNorm(groups, cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # functional calls: at batch 1 the per-module call overhead is a large share of the time
        c, n = self.conv, self.norm
        x = F.conv1d(x, c.weight, c.bias, padding=c.padding)
        return F.mish(F.group_norm(x, n.num_groups, n.weight, n.bias, n.eps))


class _FiLMResBlock(nn.Module):
    def __init__(self, cin: int, cout: int, time_dim: int, cond_dim: int, kernel: int,
                 groups: int) -> None:
        super().__init__()
        self.out_channels = cout
        self.block1 = _ConvNormMish(cin, cout, kernel, groups)
        self.block2 = _ConvNormMish(cout, cout, kernel, groups)
        self.film_time = nn.Linear(time_dim, 2 * cout)
        self.film_cond = nn.Linear(cond_dim, 2 * cout, bias=False) if cond_dim > 0 else None
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else None

    def forward(self, x: torch.Tensor, scale: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """FiLM ``scale`` and ``bias``: ``(B, cout, 1)`` each."""
        out = self.block1.forward(x)
        out = self.block2.forward(torch.addcmul(bias, scale, out))
        if self.skip is None:
            return out + x
        return out + F.conv1d(x, self.skip.weight, self.skip.bias)


class ConditionalUnet1D(nn.Module):
    """Noise-prediction network ``eps(a^k, c, k)``.

    Parameters
    ----------
    action_dim
        ``A``.
    cond_dim
        Size of the global conditioning vector (may be 0).
    down_dims
        Channels of each level (Diffusion Policy: ``(256, 512, 1024)``).
    step_embed_dim
        Size of the diffusion-step embedding.
    kernel_size, n_groups
        Conv kernel and GroupNorm groups.
    """

    def __init__(self, action_dim: int, cond_dim: int, down_dims: Sequence[int] = (256, 512, 1024),
                 step_embed_dim: int = 128, kernel_size: int = 5, n_groups: int = 8) -> None:
        super().__init__()
        dims = [action_dim] + list(down_dims)
        self.downsampling = 2 ** (len(down_dims) - 1)
        self.time_mlp = nn.Sequential(SinusoidalEmbedding(step_embed_dim),
                                      nn.Linear(step_embed_dim, 4 * step_embed_dim), nn.Mish(),
                                      nn.Linear(4 * step_embed_dim, step_embed_dim))

        def block(cin: int, cout: int) -> _FiLMResBlock:
            return _FiLMResBlock(cin, cout, step_embed_dim, cond_dim, kernel_size, n_groups)

        pairs = list(zip(dims[:-1], dims[1:]))
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(nn.ModuleList([
                block(cin, cout), block(cout, cout),
                nn.Conv1d(cout, cout, 3, 2, 1) if not last else nn.Identity()]))
        top = dims[-1]
        self.mid = nn.ModuleList([block(top, top), block(top, top)])
        self.up = nn.ModuleList()
        for cin, cout in reversed(pairs[1:]):
            self.up.append(nn.ModuleList([
                block(2 * cout, cin), block(cin, cin), nn.ConvTranspose1d(cin, cin, 4, 2, 1)]))
        start = down_dims[0]
        self.final = nn.Sequential(_ConvNormMish(start, start, kernel_size, n_groups),
                                   nn.Conv1d(start, action_dim, 1))
        self._blocks = [m for m in self.modules() if isinstance(m, _FiLMResBlock)]

    # --- FiLM -------------------------------------------------------------------------------
    def _time_film(self, timesteps: torch.Tensor) -> list[torch.Tensor]:
        emb = F.mish(self.time_mlp(timesteps))
        return [b.film_time(emb) for b in self._blocks]

    def _cond_film(self, cond: torch.Tensor | None) -> list[torch.Tensor] | None:
        if cond is None or self._blocks[0].film_cond is None:
            return None
        c = F.mish(cond)
        return [b.film_cond(c) for b in self._blocks]

    def _split(self, films: list[torch.Tensor]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        out = []
        for b, f in zip(self._blocks, films):
            c = b.out_channels
            out.append((f[:, :c, None].contiguous(), f[:, c:, None].contiguous()))
        return out

    def film_for_sampling(self, timesteps: torch.Tensor, cond: torch.Tensor | None
                          ) -> list[list[tuple[torch.Tensor, torch.Tensor]]]:
        """FiLM parameters for every sampling step at once.

        Returns ``films[s][block] = (scale, bias)``, each ``(B, C_block, 1)``, for each of the
        ``S`` timesteps, to be passed to :meth:`forward_film`.
        """
        time = self._time_film(timesteps)  # per block (S, 2C)
        cnd = self._cond_film(cond)  # per block (B, 2C)
        films = []
        for s in range(len(timesteps)):
            if cnd is None:
                films.append(self._split([t[s: s + 1] for t in time]))
            else:
                films.append(self._split([t[s: s + 1] + c for t, c in zip(time, cnd)]))
        return films

    # --- network ----------------------------------------------------------------------------
    def forward_film(self, sample: torch.Tensor,
                     films: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
        """Noise prediction ``(B, H, A)`` with precomputed FiLM ``(scale, bias)`` per block."""
        x = sample.transpose(1, 2)
        it = iter(films)
        skips = []
        for b1, b2, down in self.down:
            x = b2(b1(x, *next(it)), *next(it))
            skips.append(x)
            x = down(x)
        for b in self.mid:
            x = b(x, *next(it))
        for b1, b2, up in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = up(b2(b1(x, *next(it)), *next(it)))
        return self.final(x).transpose(1, 2)

    def forward(self, sample: torch.Tensor, timesteps: torch.Tensor,
                cond: torch.Tensor | None = None) -> torch.Tensor:
        """Noise prediction.

        Parameters
        ----------
        sample
            ``(B, H, A)`` noisy action chunk.
        timesteps
            ``(B,)`` diffusion steps.
        cond
            ``(B, cond_dim)`` global condition.
        """
        if sample.shape[1] % self.downsampling:
            raise ValueError(f"chunk length {sample.shape[1]} must be divisible by "
                             f"{self.downsampling} (2 ** (len(down_dims) - 1)); change horizon "
                             f"or down_dims")
        time = self._time_film(timesteps)
        cnd = self._cond_film(cond)
        films = time if cnd is None else [t + c for t, c in zip(time, cnd)]
        return self.forward_film(sample, self._split(films))
