"""Steps per second of every Memory-T-Bench task, in ``state`` and ``pixels`` mode.

Usage::

    python benchmarks/env_speed.py                                   # our tasks only
    python benchmarks/env_speed.py --ref-python /work/ref_venv/bin/python   # + gym-pusht ratio

With ``--ref-python`` (a Python whose environment has gym-pusht installed; it needs pymunk < 7,
pygame and OpenCV, so it lives in its own venv) the reference Push-T is measured in the same run,
in a subprocess, with the same protocol, and the ratio ours / reference is printed for Push-T.
Protocol: uniformly random pusher targets from a seeded generator, ``reset`` whenever an episode
ends, wall-clock time of ``steps`` calls to ``step`` (resets included), one process, one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

_REF_SNIPPET = r"""
import json, sys, time, warnings
warnings.filterwarnings("ignore")
import gymnasium as gym, numpy as np, gym_pusht  # noqa
out = {}
for mode in ("state", "pixels"):
    env = gym.make("gym_pusht/PushT-v0", obs_type=mode)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    n = int(sys.argv[1]) if mode == "state" else int(sys.argv[2])
    t = time.perf_counter()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(rng.uniform(0, 512, size=2))
        if term or trunc:
            env.reset()
    out[mode] = n / (time.perf_counter() - t)
print(json.dumps(out))
"""


def measure(task_id: str, mode: str, steps: int) -> float:
    """Steps per second of ``task_id`` in observation mode ``mode``."""
    import numpy as np

    import pusht_tasks

    env = pusht_tasks.make_env(task_id, obs_mode=mode)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(rng.uniform(0, 512, size=2))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--state-steps", type=int, default=5000)
    p.add_argument("--pixel-steps", type=int, default=2000)
    p.add_argument("--ref-python", default=None,
                   help="python of a venv with gym-pusht, to measure the reference in this run")
    p.add_argument("--json", default=None, help="also write the numbers here")
    args = p.parse_args()

    import pusht_tasks

    rows = {}
    for tid in pusht_tasks.TASK_IDS:
        rows[tid] = {"state": measure(tid, "state", args.state_steps),
                     "pixels": measure(tid, "pixels", args.pixel_steps)}
    ref = None
    if args.ref_python:
        res = subprocess.run([args.ref_python, "-c", _REF_SNIPPET, str(args.state_steps),
                              str(args.pixel_steps)], capture_output=True, text=True, check=True,
                             env={**os.environ, "OMP_NUM_THREADS": "1"})
        ref = json.loads(res.stdout.strip().splitlines()[-1])
    print("| task | state steps/s | pixels (96x96) steps/s |")
    print("|---|---|---|")
    for tid, r in rows.items():
        print(f"| {tid} | {r['state']:.0f} | {r['pixels']:.0f} |")
    if ref is not None:
        ours = rows["MemoryT/PushT-v0"]
        print(f"| gym-pusht PushT-v0 (reference) | {ref['state']:.0f} | {ref['pixels']:.0f} |")
        print(f"| ratio MemoryT/PushT-v0 / reference | {ours['state'] / ref['state']:.2f}x "
              f"| {ours['pixels'] / ref['pixels']:.2f}x |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"ours": rows, "reference": ref}, f, indent=2)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
