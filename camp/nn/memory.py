"""The action memory: an LSTM over (observation, action) steps, read out as a compressed past.

The memory :class:`ActionMemory` consumes one step per env step. Its input at step ``t`` is
``x_{t-1} = concat(f(o_{t-1}), p_{t-1}, a_{t-1})``; at ``t = 0`` a learned start token (initialised
to zeros) stands in for the missing previous step, so ``h_0`` has seen nothing of the past.
A linear readout maps ``h_t`` to the coefficients of the past action window in a fixed basis
(:class:`TrajectoryBasis`): the first ``K`` orthonormal DCT-II vectors (the paper), the first
``K`` real Fourier pairs (the DFT ablation), or the identity (the raw-waypoints ablation).

Conventions (fixed here, tested in ``tests/test_camp_memory.py``):

* **Window order.** The past window at step ``t`` has ``L`` slots; slot ``j`` holds
  ``a_{t-1-j}``: slot 0 is the most recent action, slot ``L-1`` the oldest. With this order the
  paper's consistency term reads literally: slot ``j`` at time ``t`` and slot ``j + N`` at time
  ``t + N`` name the same action, so ``a_past_t[:L-N]`` must equal ``a_past_{t+N}[N:]``.
* **Padding.** Slots that fall before the episode start (``t - 1 - j < 0``) hold the first action
  ``a_0`` (edge padding): the robot "was" at its first target before the episode began. A
  perfect reconstructor of edge-padded windows is consistent in the sense above, so
  ``L_cons == 0`` exactly for it.
* **Dimensions.** Only the action dimensions that vary in the demonstrations (``d_a'``) are
  reconstructed; the caller selects them. Actions are the normalized ones (``[-1, 1]``).
* **Loss scales.** ``L_rec`` sums ``w_k * ||c_hat_k - c_k||^2`` over the coefficients and the
  action dims and averages over valid steps. Frequency weights ``w_k = exp(-gamma k / (K-1))``
  use the 0-based frequency index (``w_0 = 1``, ``w_{K-1} = e^-gamma``); the DFT pairs share the
  weight of their frequency; the raw target has no frequencies and uses ``w = 1``.
  ``L_cons`` averages the squared disagreement (summed over action dims) over the offsets, the
  overlapping slots and the valid step pairs.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch
from torch import nn

TARGETS = ("dct", "dft", "raw")


def dct_basis(length: int, k: int) -> np.ndarray:
    """The first ``k`` orthonormal DCT-II basis vectors of length ``length``, as columns.

    ``B[n, k] = s_k cos(pi (n + 1/2) k / L)`` with ``s_0 = sqrt(1/L)``, ``s_k = sqrt(2/L)``, so
    ``B.T @ x`` equals ``scipy.fft.dct(x, type=2, norm="ortho")[:k]``.

    Returns
    -------
    np.ndarray
        ``(length, k)`` float64 matrix with orthonormal columns.
    """
    if not 1 <= k <= length:
        raise ValueError(f"need 1 <= k <= length for a DCT basis, got k={k}, length={length}")
    n = np.arange(length)[:, None] + 0.5
    freq = np.arange(k)[None, :]
    basis = np.cos(np.pi * n * freq / length) * math.sqrt(2.0 / length)
    basis[:, 0] = 1.0 / math.sqrt(length)
    return basis


def dft_basis(length: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The real form of the first ``k`` DFT frequencies: orthonormal cosine and sine columns.

    Columns are ``[cos_0, cos_1, sin_1, ..., cos_{k-1}, sin_{k-1}]`` (``sin_0`` is identically
    zero and left out), each scaled to unit norm. Coefficients relate to ``np.fft.rfft``:
    ``c[cos_f] = s_f Re X_f`` and ``c[sin_f] = -s_f Im X_f`` with ``s_0 = sqrt(1/L)``,
    ``s_f = sqrt(2/L)``. ``k`` is clamped to ``ceil(L/2)`` so that no sine column vanishes.

    Returns
    -------
    basis, freqs
        ``(length, 2k - 1)`` matrix and the frequency index of each column.
    """
    if length < 1 or k < 1:
        raise ValueError(f"need length >= 1 and k >= 1, got length={length}, k={k}")
    k = min(k, (length + 1) // 2)
    n = np.arange(length)
    cols, freqs = [np.full(length, 1.0 / math.sqrt(length))], [0]
    for f in range(1, k):
        cols.append(np.cos(2 * np.pi * f * n / length) * math.sqrt(2.0 / length))
        cols.append(np.sin(2 * np.pi * f * n / length) * math.sqrt(2.0 / length))
        freqs += [f, f]
    return np.stack(cols, axis=1), np.asarray(freqs)


class TrajectoryBasis(nn.Module):
    """The reconstruction target: a fixed basis for the past action window, with loss weights.

    Parameters
    ----------
    kind
        ``"dct"`` (paper), ``"dft"`` or ``"raw"`` (identity basis: reconstruct the waypoints).
    window
        ``L``, the number of past actions in the window.
    num_coefficients
        ``K`` for ``dct``/``dft`` (clamped to what the window allows); ignored for ``raw``.
    gamma
        Frequency-weight decay of the reconstruction loss.
    """

    def __init__(self, kind: str, window: int, num_coefficients: int, gamma: float) -> None:
        super().__init__()
        if kind not in TARGETS:
            raise ValueError(f"recon_target must be one of {TARGETS}, got {kind!r}")
        self.kind, self.window = kind, int(window)
        if kind == "dct":
            k = min(num_coefficients, window)
            basis = dct_basis(window, k)
            freqs = np.arange(k)
        elif kind == "dft":
            basis, freqs = dft_basis(window, num_coefficients)
        else:
            basis = np.eye(window)
            freqs = None
        if freqs is None:
            weights = np.ones(basis.shape[1])
        else:
            top = max(int(freqs.max()), 1)
            weights = np.exp(-gamma * freqs / top)
        self.register_buffer("basis", torch.as_tensor(basis, dtype=torch.float32))
        self.register_buffer("weights", torch.as_tensor(weights, dtype=torch.float32))

    @property
    def num_coefficients(self) -> int:
        """Number of coefficients per action dimension the readout produces."""
        return int(self.basis.shape[1])

    def coefficients(self, windows: torch.Tensor) -> torch.Tensor:
        """Project windows ``(..., L, D)`` onto the basis: ``(..., n_coef, D)``."""
        return torch.einsum("lk,...ld->...kd", self.basis, windows)

    def reconstruct(self, coefficients: torch.Tensor) -> torch.Tensor:
        """Windows ``(..., L, D)`` from coefficients ``(..., n_coef, D)``."""
        return torch.einsum("lk,...kd->...ld", self.basis, coefficients)


def past_windows(actions: torch.Tensor, window: int) -> torch.Tensor:
    """Edge-padded past windows: ``out[t, j] = actions[max(t - 1 - j, 0)]``.

    Parameters
    ----------
    actions
        ``(T, D)`` actions of one episode.
    window
        ``L``.

    Returns
    -------
    torch.Tensor
        ``(T, L, D)``; slot 0 is the most recent action (see the module docstring).
    """
    t = torch.arange(actions.shape[0], device=actions.device)[:, None]
    j = torch.arange(window, device=actions.device)[None, :]
    return actions[(t - 1 - j).clamp(min=0)]


def reconstruction_loss(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor,
                        mask: torch.Tensor | None = None) -> torch.Tensor:
    """Frequency-weighted coefficient loss ``sum_k w_k ||c_hat_k - c_k||^2``, averaged over steps.

    Parameters
    ----------
    pred, target
        ``(..., n_coef, D)`` coefficients.
    weights
        ``(n_coef,)`` frequency weights.
    mask
        ``(...)`` bool, which steps count (padding excluded); all when None.
    """
    per_step = (((pred - target) ** 2).sum(-1) * weights).sum(-1)
    if mask is None:
        return per_step.mean()
    m = mask.to(per_step.dtype)
    return (per_step * m).sum() / m.sum().clamp(min=1.0)


def consistency_loss(recon: torch.Tensor, offsets: Sequence[int],
                     mask: torch.Tensor | None = None) -> torch.Tensor:
    """Temporal consistency of reconstructed windows ``N`` steps apart.

    ``mean_N mean_{t, j < L-N} || recon[t, j] - recon[t + N, j + N] ||^2``: slot ``j`` at ``t``
    and slot ``j + N`` at ``t + N`` both hold ``a_{t-1-j}``.

    Parameters
    ----------
    recon
        ``(B, T, L, D)`` reconstructed past windows (slot 0 = most recent).
    offsets
        The offsets ``N``; those with ``N >= L`` or ``N >= T`` are skipped.
    mask
        ``(B, T)`` bool of valid steps; a pair counts when both of its steps are valid.
    """
    _, steps, window, _ = recon.shape
    if mask is None:
        mask = torch.ones(recon.shape[:2], dtype=torch.bool, device=recon.device)
    terms = []
    for n in offsets:
        if n <= 0 or n >= window or n >= steps:
            continue
        diff = ((recon[:, :-n, : window - n] - recon[:, n:, n:]) ** 2).sum(-1).mean(-1)
        valid = (mask[:, :-n] & mask[:, n:]).to(diff.dtype)
        if valid.sum() > 0:
            terms.append((diff * valid).sum() / valid.sum())
    if not terms:
        return recon.new_zeros(())
    return torch.stack(terms).mean()


class ActionMemory(nn.Module):
    """The recurrent memory ``E_theta`` (2-layer LSTM) with its linear readout ``g_phi``.

    Parameters
    ----------
    input_dim
        Size of the per-step input ``x`` (features, proprioception, action).
    hidden_dim
        ``d_h``.
    num_layers
        LSTM layers.
    basis
        The reconstruction target.
    target_dim
        ``d_a'``, the number of action dims reconstructed.
    """

    def __init__(self, input_dim: int, hidden_dim: int, num_layers: int, basis: TrajectoryBasis,
                 target_dim: int) -> None:
        super().__init__()
        self.hidden_dim, self.num_layers, self.target_dim = hidden_dim, num_layers, target_dim
        self.lstm = nn.LSTM(input_dim, hidden_dim, num_layers, batch_first=True)
        self.start_token = nn.Parameter(torch.zeros(input_dim))
        self.basis = basis
        self.readout = nn.Linear(hidden_dim, basis.num_coefficients * target_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Hidden states for whole sequences (training).

        Parameters
        ----------
        x
            ``(B, T, input_dim)``: row ``t`` is the step input built from ``(o_t, a_t)``.

        Returns
        -------
        torch.Tensor
            ``(B, T, d_h)``: ``h_t`` has consumed the start token and ``x_0 .. x_{t-1}``.
        """
        start = self.start_token.expand(x.shape[0], 1, -1)
        inputs = torch.cat([start, x[:, :-1]], dim=1)
        h, _ = self.lstm(inputs)
        return h

    def initial_state(self, batch: int, device: torch.device | str | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero LSTM state ``(h, c)``, each ``(num_layers, B, d_h)``."""
        shape = (self.num_layers, batch, self.hidden_dim)
        dev = device if device is not None else self.start_token.device
        return torch.zeros(shape, device=dev), torch.zeros(shape, device=dev)

    def step(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]
             ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Advance one step (inference): ``x`` is ``(B, input_dim)``; returns ``h (B, d_h)``."""
        out, new_state = self.lstm(x[:, None], state)
        return out[:, 0], new_state

    def coefficients(self, h: torch.Tensor) -> torch.Tensor:
        """Readout ``(..., d_h) -> (..., n_coef, d_a')``."""
        return self.readout(h).unflatten(-1, (self.basis.num_coefficients, self.target_dim))
