"""What every policy's training shares: run folders, metric logging, the optimizer, the schedule,
and the :class:`Trainer` base (random streams, saved state).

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

import numpy as np
import torch

from camp.train_state import TrainState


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


def adamw(params: Any, lr: float, weight_decay: float,
          betas: tuple[float, float] = (0.9, 0.999)) -> torch.optim.AdamW:
    """AdamW with the fused kernel where this torch has it (CPU since 2.4), else ``foreach``.

    Why: the update is a visible share of a small U-Net's step on one CPU thread. Per-tensor
    (the CPU default) and ``foreach`` both run ~6 ops per parameter tensor; fused runs one pass:
    49 -> 43 ms per step at batch 64 for the ``cpu`` preset's U-Net (``foreach`` vs fused).
    """
    try:
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, betas=betas,
                                 fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, betas=betas,
                                 foreach=True)


class Trainer:
    """What every policy's trainer holds: the network, the flat data, the random streams, the
    log, and the saved state it resumes from.

    Parameters
    ----------
    net, data, cfg
        The network, the flat dataset (:class:`camp.data.flat.FlatData`) and the resolved
        hyperparameters.
    seed
        Seeds the data order (numpy Generator) and the training noise (torch Generator).
    logger
        Where metrics go.
    verbose
        Progress bars when true.
    state
        Saves the trainer's state now and then, and holds a loaded one to resume from
        (:mod:`camp.train_state`); None trains without saving.
    """

    def __init__(self, net: torch.nn.Module, data: Any, cfg: dict[str, Any], seed: int,
                 logger: MetricLogger, verbose: bool, state: TrainState | None = None) -> None:
        self.net, self.data, self.cfg = net, data, cfg
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.logger, self.verbose = logger, verbose
        self.summary: dict[str, Any] = {}
        self.state = state
        # called as ``snapshot(head_step, ema)`` after every head step (learning curves:
        # :func:`camp.base.BasePolicy.fit`'s ``snapshot_every``); None takes none
        self.snapshot = None

    def _random_steps(self) -> torch.Tensor:
        """``batch_size`` flat step indices drawn uniformly from the dataset."""
        return torch.as_tensor(self.rng.integers(0, self.data.n_steps, int(self.cfg["batch_size"])),
                               device=self.data.actions.device)

    def _log_if_due(self, stage: str, step: int, steps: int, mean: RunningMean, sched: Any,
                    bar: Any, show: tuple[str, str], first: dict[str, float] | None = None,
                    extra: Any = None) -> None:
        """After step ``step`` (0-based): every ``log_every`` steps and at the last, log the
        running means, the learning rate (``{prefix}/lr``, the prefix of ``show``'s metric) and
        ``first``; ``extra(metrics)`` may add to them. ``show`` = (label, metric) for the bar."""
        if (step + 1) % self.cfg["log_every"] != 0 and step + 1 != steps:
            return
        m = mean.pop()
        label, key = show
        self.last_lrs = sched.get_last_lr()  # every parameter group's, for ``extra``
        m[key.split("/")[0] + "/lr"] = self.last_lrs[0]
        if extra is not None:
            extra(m)
        self.logger.log(stage, step + 1, {**(first or {}), **m})
        bar.set_postfix({label: f"{m[key]:.4f}"})

    # --- saved state ---------------------------------------------------------------------------
    def _save_if_due(self, stage: str, step: int, opt: torch.optim.Optimizer, sched: Any,
                     mean: RunningMean, force: bool = False, **extra: Any) -> None:
        if self.state is None or not (force or self.state.due()):
            return
        self.state.save(stage, step, {
            "net": self.net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
            "mean": mean.state(), "rng": self.rng.bit_generator.state,
            "gen": self.gen.get_state(), "summary": dict(self.summary),
            "history": list(self.logger.history), **extra})

    def _restore_streams(self, saved: dict[str, Any]) -> None:
        """The random streams, summary and log of a saved state."""
        self.rng.bit_generator.state = saved["rng"]
        self.gen.set_state(saved["gen"])
        self.summary = dict(saved["summary"])
        self.logger.reset(saved["history"])

    def _restore(self, saved: dict[str, Any], opt: torch.optim.Optimizer, sched: Any,
                 mean: RunningMean) -> int:
        """Load a saved state into the trainer; returns the step to go on from."""
        self.net.load_state_dict(saved["net"])
        opt.load_state_dict(saved["opt"])
        sched.load_state_dict(saved["sched"])
        mean.load(saved["mean"])
        self._restore_streams(saved)
        if self.verbose:
            print(f"[camp] resuming {saved['stage']} at step {saved['step']} from "
                  f"{self.state.path}")
        return int(saved["step"])
