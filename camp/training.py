"""What every policy's training shares: run folders, metric logging, the optimizer, the schedule.

The method-specific stages live with each policy (:mod:`camp.policies.dp.training` trains a
diffusion head, :mod:`camp.policies.camp.training` adds CAMP's memory pretraining); resumable
training state is :mod:`camp.train_state`.
"""

from __future__ import annotations

import datetime as _dt
import json
import time
from pathlib import Path
from typing import Any

import torch


def run_name(task: str | None, method: str, seed: int) -> str:
    """Run folder name ``{task}__{method}__{seed}__{time}`` (``/`` in task ids becomes ``_``)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return f"{(task or 'task').replace('/', '_')}__{method}__{seed}__{stamp}"


class MetricLogger:
    """Namespaced metrics to ``metrics.jsonl`` in the run folder (when there is one) and to
    ``history`` (a list of records kept on the estimator)."""

    def __init__(self, run_dir: Path | None, history: list[dict]) -> None:
        self.run_dir, self.history = run_dir, history
        self._file = None
        if run_dir is not None:
            run_dir.mkdir(parents=True, exist_ok=True)
            self._file = open(run_dir / "metrics.jsonl", "a")

    def log(self, stage: str, step: int, metrics: dict[str, float]) -> None:
        rec = {"stage": stage, "step": int(step), **{k: float(v) for k, v in metrics.items()},
               "time": time.time()}
        self.history.append(rec)
        if self._file is not None:
            self._file.write(json.dumps(rec) + "\n")
            self._file.flush()

    def reset(self, records: list[dict]) -> None:
        """Replace the metrics so far with ``records`` (a resumed fit drops the lines logged after
        its saved state)."""
        self.history[:] = list(records)
        if self._file is not None:
            self._file.close()
            path = self.run_dir / "metrics.jsonl"
            path.write_text("".join(json.dumps(r) + "\n" for r in self.history))
            self._file = open(path, "a")

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class RunningMean:
    """Running means of scalars between two log lines."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.n: dict[str, int] = {}

    def add(self, **values: float) -> None:
        for k, v in values.items():
            self.sums[k] = self.sums.get(k, 0.0) + float(v)
            self.n[k] = self.n.get(k, 0) + 1

    def pop(self) -> dict[str, float]:
        out = {k: self.sums[k] / self.n[k] for k in self.sums}
        self.sums, self.n = {}, {}
        return out

    def state(self) -> dict[str, dict]:
        return {"sums": dict(self.sums), "n": dict(self.n)}

    def load(self, state: dict[str, dict]) -> None:
        self.sums, self.n = dict(state["sums"]), dict(state["n"])


def cosine_schedule(optimizer: torch.optim.Optimizer, warmup: int, total: int) -> Any:
    """Linear warm-up over ``min(warmup, total / 10)`` steps, then cosine decay to 0 by ``total``."""
    from diffusers.optimization import get_cosine_schedule_with_warmup

    return get_cosine_schedule_with_warmup(optimizer, min(warmup, max(total // 10, 1)), total)


def adamw(params: Any, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """AdamW with the fused kernel where this torch has it (CPU since 2.4), else ``foreach``.

    Why: the update is a visible share of a small U-Net's step on one CPU thread. Per-tensor
    (the CPU default) and ``foreach`` both run ~6 ops per parameter tensor; fused runs one pass:
    49 -> 43 ms per step at batch 64 for the ``cpu`` preset's U-Net (``foreach`` vs fused).
    """
    try:
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, foreach=True)
