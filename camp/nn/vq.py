"""Vector quantization of the memory state, with the straight-through estimator.

``z = argmin_e ||h - e||``, ``h_q = h + sg[z - h]`` (forward value ``z``, gradient of the
identity), loss ``||sg[h] - z||^2 + beta ||h - sg[z]||^2`` (codebook + commitment), each term a
mean over elements as in VQ-VAE implementations.

The codebook is initialised from samples of ``h`` (:meth:`VectorQuantizer.init_from`) when the
memory is known, so that no code starts dead far from the data; the estimator does this at the
start of head training (after pretraining, or from the untrained LSTM for ``joint``).
"""

from __future__ import annotations

import torch
from torch import nn


class VectorQuantizer(nn.Module):
    """Nearest-codebook quantizer.

    Parameters
    ----------
    num_codes
        ``K_q``.
    dim
        Size of the vectors quantized (``d_h``).
    beta
        Commitment weight.
    """

    def __init__(self, num_codes: int, dim: int, beta: float) -> None:
        super().__init__()
        self.num_codes, self.beta = num_codes, beta
        self.codebook = nn.Parameter(torch.empty(num_codes, dim).uniform_(-1.0 / num_codes,
                                                                           1.0 / num_codes))

    def indices(self, h: torch.Tensor) -> torch.Tensor:
        """Index of the nearest code for each row of ``h (..., dim)``."""
        flat = h.reshape(-1, h.shape[-1])
        # squared distances without forming (N, K, dim); the ||h||^2 term does not change argmin
        d = (self.codebook ** 2).sum(1)[None, :] - 2.0 * flat @ self.codebook.t()
        return d.argmin(dim=1).reshape(h.shape[:-1])

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Quantize.

        Returns
        -------
        h_q, loss, indices
            Straight-through quantized vectors (same shape as ``h``), the VQ loss (scalar),
            the code indices.
        """
        idx = self.indices(h)
        z = self.codebook[idx]
        loss = ((h.detach() - z) ** 2).mean() + self.beta * ((h - z.detach()) ** 2).mean()
        h_q = h + (z - h).detach()
        return h_q, loss, idx

    @torch.no_grad()
    def init_from(self, samples: torch.Tensor, generator: torch.Generator) -> None:
        """Set the codebook to distinct random rows of ``samples (N, dim)`` (with a little noise
        where there are fewer samples than codes, so that codes stay distinct)."""
        flat = samples.reshape(-1, samples.shape[-1]).to(self.codebook)
        n = flat.shape[0]
        if n == 0:
            return
        if n >= self.num_codes:
            pick = torch.randperm(n, generator=generator)[: self.num_codes]
        else:
            pick = torch.randint(0, n, (self.num_codes,), generator=generator)
        codes = flat[pick.to(flat.device)].clone()
        scale = flat.std().clamp(min=1e-3)
        noise = torch.randn(codes.shape, generator=generator).to(codes) * 0.01 * scale
        self.codebook.copy_(codes + noise)


def perplexity(indices: torch.Tensor, num_codes: int) -> float:
    """``exp(entropy)`` of the code usage: 1 when one code is used, ``num_codes`` at uniform use."""
    counts = torch.bincount(indices.reshape(-1).cpu(), minlength=num_codes).double()
    p = counts / counts.sum().clamp(min=1.0)
    entropy = -(p[p > 0] * p[p > 0].log()).sum()
    return float(entropy.exp())


def usage(indices: torch.Tensor, num_codes: int) -> float:
    """Fraction of the codebook used at least once by ``indices``."""
    return float(torch.unique(indices.reshape(-1)).numel()) / num_codes
