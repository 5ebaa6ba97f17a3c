"""Resumable training: the trainer's whole state in the run folder, so an interrupted fit goes on.

Why: a ``cpu``-preset CAMP at 4x the head steps trains for well over an hour on one core, longer
than a job or a session may live. :class:`TrainState` writes ``train_state.pt`` into the run
folder every few minutes and, on Ctrl-C or SIGTERM, once more at the end of the step in
progress. A later ``fit`` with the same run folder, configuration, seed and demonstrations loads
it and continues from that step. Everything the next steps depend on is in it (weights, optimizer
and schedule, EMA, the numpy and torch random streams, the running log means and the metrics so
far), so the resumed fit ends with the same weights, bit for bit, as an uninterrupted one on the
same machine.

With several processes (:mod:`camp.distributed`) only rank 0 writes (``writer``); every rank
reads the state to resume, and ranks > 0 derive their own random streams from it.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import torch

FILE_NAME = "train_state.pt"
STATE_VERSION = 1
STAGES = ("pretrain", "head")


def fingerprint(method: str, seed: int, cfg: dict, spec: dict, actions: torch.Tensor) -> str:
    """What must match for a saved state to continue this fit: the setting and the data."""
    digest = hashlib.sha1(actions.detach().cpu().contiguous().numpy().tobytes()).hexdigest()
    return json.dumps({"method": method, "seed": int(seed), "config": cfg, "spec": spec,
                       "actions_sha1": digest}, sort_keys=True, default=str)


class TrainState:
    """Saves and restores one fit's state in ``run_dir/train_state.pt``.

    Parameters
    ----------
    run_dir
        The fit's run folder.
    fingerprint
        :func:`fingerprint` of this fit; a saved state with another one is refused.
    every_s
        Seconds between periodic saves.
    writer
        Whether this process writes the state (rank 0 of a multi-process fit; the others only
        read it to resume).
    rank
        This process's rank: ranks > 0 resume with streams derived from the saved ones.
    """

    def __init__(self, run_dir: Path, fingerprint: str, every_s: float = 300.0,
                 writer: bool = True, rank: int = 0) -> None:
        self.path = Path(run_dir) / FILE_NAME
        self.writer, self.rank = bool(writer), int(rank)
        self.fingerprint = fingerprint
        self.every_s = float(every_s)
        self.stop_requested = False
        # a multi-process fit acts on a stop only once every process knows of it
        # (camp.distributed combines ``stop_asked`` at each step into ``stop_requested``)
        self.stop_asked = False
        self.collective_stop = False
        self._last_save = time.monotonic()
        self._old_handlers: dict[int, Any] = {}
        self.loaded: dict[str, Any] | None = None

    # --- loading -------------------------------------------------------------------------------
    def load(self) -> dict[str, Any] | None:
        """The saved state of this fit, or None when the folder holds none."""
        if not self.path.exists():
            return None
        try:
            state = torch.load(self.path, map_location="cpu", weights_only=True)
        except Exception as e:
            raise ValueError(f"{self.path} is not a readable training state ({e}); delete it to "
                             f"train from the start") from e
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"{self.path} is training state version {state.get('version')}, "
                             f"this camp writes version {STATE_VERSION}: delete it to train from "
                             f"the start")
        if state["fingerprint"] != self.fingerprint:
            raise ValueError(f"{self.path} holds an interrupted fit of another setting (method, "
                             f"seed, hyperparameters or demonstrations differ): rerun that "
                             f"setting to finish it, use another run folder, or delete "
                             f"{FILE_NAME} to start over")
        if self.rank:
            from camp.distributed import rank_streams

            state = rank_streams(state, self.rank)
        self.loaded = state
        return state

    def resumes_after(self, stage: str) -> bool:
        """True when the loaded state is past ``stage`` (that stage is skipped)."""
        return (self.loaded is not None
                and STAGES.index(self.loaded["stage"]) > STAGES.index(stage))

    def take(self, stage: str) -> dict[str, Any] | None:
        """The loaded state if it was saved inside ``stage`` (used once)."""
        if self.loaded is None or self.loaded["stage"] != stage:
            return None
        state, self.loaded = self.loaded, None
        return state

    # --- saving --------------------------------------------------------------------------------
    def due(self) -> bool:
        return self.stop_requested or time.monotonic() - self._last_save >= self.every_s

    def save(self, stage: str, step: int, parts: dict[str, Any]) -> None:
        """Write the state atomically (a crash while writing leaves the previous one)."""
        if self.writer:
            state = {"version": STATE_VERSION, "fingerprint": self.fingerprint, "stage": stage,
                     "step": int(step), "saved_at": time.time(), **parts}
            tmp = self.path.with_name(self.path.name + ".tmp")
            torch.save(state, tmp)
            os.replace(tmp, self.path)
        self._last_save = time.monotonic()
        if self.stop_requested:
            raise KeyboardInterrupt(f"training interrupted at {stage} step {step}; its state is "
                                    f"in {self.path}: run the same fit with the same run folder "
                                    f"to go on")

    def remove(self) -> None:
        """Forget the state once the fit has finished (its checkpoint is the result)."""
        if self.writer:
            self.path.unlink(missing_ok=True)

    # --- interruption --------------------------------------------------------------------------
    def _request_stop(self, signum: int, frame: Any) -> None:
        if self.stop_asked:  # a second Ctrl-C stops at once
            raise KeyboardInterrupt
        self.stop_asked = True
        if not self.collective_stop:
            self.stop_requested = True

    def __enter__(self) -> "TrainState":
        """Ctrl-C and SIGTERM finish the current step, save, then raise KeyboardInterrupt."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old_handlers[sig] = signal.signal(sig, self._request_stop)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._old_handlers.items():
            signal.signal(sig, handler)
        self._old_handlers = {}
