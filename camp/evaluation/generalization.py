"""How well a trained diffusion head fits demonstrations it never saw: its fit gap.

:func:`fit_gap` measures the head's own training loss (``L_DP``, the denoising loss on action
chunks) on training demonstrations and on held-out ones, at the same fixed noise draws, with the
EMA weights the policy acts with. CAMP's memory runs teacher-forced over each whole
demonstration, as in training, and its code conditions the head.

Why: a memory code that, together with the observation, tells the training demonstrations apart
lets the head fit them by heart. That shows as a lower training loss than Diffusion Policy's and
a higher held-out one, long before 50 evaluation episodes can tell two success rates apart, and
it needs no simulator. ``camp-cli fit-gap`` runs it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np
import torch

#: the methods whose head denoises the future action chunk alone (PTP's also denoises its past
#: actions, ACT has no diffusion loss)
CHUNK_DIFFUSION_METHODS = ("dp", "camp")


@dataclass
class FitGap:
    """One model's head loss on training and held-out demonstrations."""

    model: str
    train_loss: float
    heldout_loss: float
    train_steps: int
    heldout_steps: int
    draws: int

    @property
    def ratio(self) -> float:
        """Held-out loss over training loss (1 fits unseen demonstrations as well)."""
        return self.heldout_loss / self.train_loss if self.train_loss > 0 else float("inf")

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "ratio": self.ratio}


@torch.no_grad()
def head_loss(est: Any, episodes: Sequence[Any], draws: int = 8, seed: int = 0,
              chunk: int = 2048) -> float:
    """Mean ``L_DP`` of ``est``'s inference weights over every step of ``episodes``.

    Each step's chunk is noised ``draws`` times at random diffusion steps from a generator seeded
    with ``seed``, so two models (or two demonstration sets of the same length) see the same
    draws.
    """
    from camp.data.flat import build_flat_data
    from camp.evaluation.memory_probe import trace_memory

    if getattr(est, "_method", None) not in CHUNK_DIFFUSION_METHODS:
        raise ValueError(f"the fit gap is measured on a diffusion head that denoises the future "
                         f"chunk ({', '.join(CHUNK_DIFFUSION_METHODS)}); this is "
                         f"{type(est).__name__}")
    if not episodes:
        raise ValueError("no demonstrations to measure the head loss on")
    est._check_fitted()
    net, cfg, spec = est.model_, est.config_, est.spec_
    ref = spec.get("relative_reference")
    was = net.training
    net.eval()
    data = build_flat_data(episodes, spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                           est.normalizer_, cfg["horizon"], cfg["n_obs_steps"], net,
                           torch.device("cpu"), tuple(ref) if ref is not None else None)
    context = None
    if getattr(net, "memory", None) is not None:
        context = torch.as_tensor(trace_memory(est, episodes, data).code, dtype=data.chunks.dtype)
    gen = torch.Generator().manual_seed(int(seed))
    n = data.chunks.shape[0]
    total = 0.0
    for lo in range(0, n, chunk):
        pos = torch.arange(lo, min(lo + chunk, n))
        hist = data.history[pos]
        flat = hist.reshape(-1)
        enc = net.encode(data.lowdim[flat], {k: data.images[k][flat] for k in net.image_keys})
        cond = net.condition(net.obs_features(enc).unflatten(0, hist.shape),
                             None if context is None else context[pos])
        for _ in range(draws):
            total += float(net.head.loss(data.chunks[pos], cond, gen)) * len(pos)
    net.train(was)
    return total / (draws * n)


def fit_gap(est: Any, train_episodes: Sequence[Any], heldout_episodes: Sequence[Any],
            draws: int = 8, seed: int = 0, name: str = "") -> FitGap:
    """:func:`head_loss` of ``est`` on its training demonstrations and on held-out ones."""
    steps = lambda eps: sum(len(ep.actions) for ep in eps)  # noqa: E731
    return FitGap(name, head_loss(est, train_episodes, draws, seed),
                  head_loss(est, heldout_episodes, draws, seed), steps(train_episodes),
                  steps(heldout_episodes), draws)


def format_fit_gaps(rows: Sequence[FitGap], width: int | None = None) -> str:
    """A table of :class:`FitGap` rows, one model per line (``width``: of the model column)."""
    width = width or max([len(r.model) for r in rows] + [5])
    lines = [f"{'model':<{width}}  {'train L_DP':>10}  {'held-out':>10}  {'ratio':>6}"]
    for r in rows:
        lines.append(f"{r.model:<{width}}  {r.train_loss:>10.5f}  {r.heldout_loss:>10.5f}  "
                     f"{r.ratio:>6.2f}")
    return "\n".join(lines)


def fit_gap_summary(rows: Sequence[FitGap]) -> dict[str, Any]:
    """The JSON form of a comparison: every row, and the mean ratio."""
    return {"models": [r.to_dict() for r in rows],
            "mean_ratio": float(np.mean([r.ratio for r in rows])) if rows else None}
