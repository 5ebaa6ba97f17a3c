"""Normalization of actions and low-dimensional observations, stored with the model.

Min-max to ``[-1, 1]`` per dimension (Diffusion Policy's "limits" normalizer: the diffusion head
clips samples to ``[-1, 1]``, so actions must fill that range). A dimension that never varies in
the data maps to 0 and back to its constant value, whatever the model put there: the head's
output in such a dimension (an end-effector angle or a gripper command the demonstrations never
change) is whatever it did not learn to denoise, up to 1 from 0, and would otherwise reach the
robot as an offset (and the memory as an input it never saw in training). Checkpoints saved
before that rule (their ``normalizer.json`` lacks ``_exact_constants``) keep passing the offset
through, so they act as they did. Images are not normalized here: the image encoder maps
``uint8`` to ``[-1, 1]`` itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

_EPS = 1e-6


class Normalizer:
    """Per-key affine maps ``x -> x * scale + offset``.

    Parameters
    ----------
    stats
        ``{key: {"min": array, "max": array}}``.
    exact_constants
        :meth:`unnormalize` gives a constant dimension its constant (True), or passes the
        normalized value through as an offset (False: checkpoints saved before the rule).
    """

    def __init__(self, stats: dict[str, dict[str, np.ndarray]], exact_constants: bool = True) -> None:
        self.stats = {k: {"min": np.asarray(v["min"], np.float32),
                          "max": np.asarray(v["max"], np.float32)} for k, v in stats.items()}
        self.exact_constants = bool(exact_constants)
        self._affine: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._keep: dict[str, np.ndarray] = {}  # 1 for a varying dimension, 0 for a constant one
        for key, s in self.stats.items():
            lo, hi = s["min"].astype(np.float64), s["max"].astype(np.float64)
            rng = hi - lo
            const = rng < _EPS
            scale = np.where(const, 1.0, 2.0 / np.where(const, 1.0, rng))
            offset = np.where(const, -lo, -1.0 - lo * scale)
            self._affine[key] = (scale.astype(np.float32), offset.astype(np.float32))
            self._keep[key] = (~const | (not self.exact_constants)).astype(np.float32)

    @classmethod
    def fit(cls, arrays: dict[str, np.ndarray]) -> "Normalizer":
        """Statistics over the rows of each ``(N, D)`` array."""
        return cls({k: {"min": np.min(v, axis=0), "max": np.max(v, axis=0)}
                    for k, v in arrays.items()})

    def affine(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """``(scale, offset)`` of ``key``: ``normalized = raw * scale + offset``."""
        return self._affine[key]

    def varying(self, key: str) -> np.ndarray:
        """Indices of the dimensions of ``key`` that vary in the data."""
        s = self.stats[key]
        return np.nonzero((s["max"].astype(np.float64) - s["min"]) >= _EPS)[0]

    def normalize(self, key: str, x: Any) -> Any:
        scale, offset = self._affine[key]
        if isinstance(x, torch.Tensor):
            return x * torch.as_tensor(scale, device=x.device) + torch.as_tensor(offset,
                                                                                 device=x.device)
        return (np.asarray(x, np.float32) * scale + offset).astype(np.float32)

    def unnormalize(self, key: str, x: Any) -> Any:
        """Raw values of normalized ``x``; a constant dimension gets its constant (see the module
        docstring; multiplying the varying ones by 1 leaves them bit for bit)."""
        scale, offset = self._affine[key]
        keep = self._keep[key]
        if isinstance(x, torch.Tensor):
            dev = x.device
            return (x * torch.as_tensor(keep, device=dev) - torch.as_tensor(offset, device=dev)) \
                / torch.as_tensor(scale, device=dev)
        return ((np.asarray(x, np.float32) * keep - offset) / scale).astype(np.float32)

    def to_dict(self) -> dict:
        """JSON-safe statistics (float32 values written exactly as float64 decimals)."""
        d: dict[str, Any] = {k: {"min": v["min"].astype(np.float64).tolist(),
                                 "max": v["max"].astype(np.float64).tolist()}
                             for k, v in self.stats.items()}
        if self.exact_constants:
            d["_exact_constants"] = True
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Normalizer":
        """Inverse of :meth:`to_dict`; statistics without ``_exact_constants`` (written before
        the rule) keep the old pass-through."""
        stats = {k: v for k, v in d.items() if k != "_exact_constants"}
        return cls({k: {"min": np.asarray(v["min"], np.float32),
                        "max": np.asarray(v["max"], np.float32)} for k, v in stats.items()},
                   exact_constants=bool(d.get("_exact_constants", False)))
