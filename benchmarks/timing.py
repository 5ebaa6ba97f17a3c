"""The timing helper the speed benchmarks share (``benchmarks/`` is on the path of its scripts;
``lerobot_speed.py`` runs in another venv and imports nothing of the project but this)."""

from __future__ import annotations

import time
from typing import Callable


def mean_time(fn: Callable[[], object], repeat: int, warmup: int = 3) -> float:
    """Seconds per call of ``fn``, the mean of ``repeat`` calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat
