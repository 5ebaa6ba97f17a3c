"""Normalization of actions and low-dimensional observations, stored with the model.

Min-max to ``[-1, 1]`` per dimension (Diffusion Policy's "limits" normalizer: the diffusion head
clips samples to ``[-1, 1]``, so actions must fill that range). A dimension that never varies in
the data maps to 0 and back to its constant value. Images are not normalized here: the image
encoder maps ``uint8`` to ``[-1, 1]`` itself.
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
    """

    def __init__(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        self.stats = {k: {"min": np.asarray(v["min"], np.float32),
                          "max": np.asarray(v["max"], np.float32)} for k, v in stats.items()}
        self._affine: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for key, s in self.stats.items():
            lo, hi = s["min"].astype(np.float64), s["max"].astype(np.float64)
            rng = hi - lo
            const = rng < _EPS
            scale = np.where(const, 1.0, 2.0 / np.where(const, 1.0, rng))
            offset = np.where(const, -lo, -1.0 - lo * scale)
            self._affine[key] = (scale.astype(np.float32), offset.astype(np.float32))

    @classmethod
    def fit(cls, arrays: dict[str, np.ndarray]) -> "Normalizer":
        """Statistics over the rows of each ``(N, D)`` array."""
        return cls({k: {"min": np.min(v, axis=0), "max": np.max(v, axis=0)}
                    for k, v in arrays.items()})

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
        scale, offset = self._affine[key]
        if isinstance(x, torch.Tensor):
            return (x - torch.as_tensor(offset, device=x.device)) / torch.as_tensor(scale,
                                                                                  device=x.device)
        return ((np.asarray(x, np.float32) - offset) / scale).astype(np.float32)

    def to_dict(self) -> dict:
        """JSON-safe statistics (float32 values written exactly as float64 decimals)."""
        return {k: {"min": v["min"].astype(np.float64).tolist(),
                    "max": v["max"].astype(np.float64).tolist()} for k, v in self.stats.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalizer":
        return cls({k: {"min": np.asarray(v["min"], np.float32),
                        "max": np.asarray(v["max"], np.float32)} for k, v in d.items()})
