"""Speed-up of vectorized evaluation (``evaluate_policy(num_envs=N)``) over the serial one.

Runs the same evaluation (same policy, same seeds, a fixed episode limit) serially and on
``--num-envs`` processes, checks that the per-episode results are the same, and prints the wall
times, the speed-up, the load average before and after, and the other processes that were using
the CPU (the machine may be shared: say so when you report the numbers).

The policy: ``--policy FOLDER``, or a CAMP at the ``cpu`` preset's sizes (its inference cost is
what matters here) fitted briefly on a few expert demonstrations of ``--task``.

Run: ``OMP_NUM_THREADS=1 python benchmarks/eval_speed.py --task MemoryT/MultiGoals-v0
--episodes 20 --num-envs 2``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import torch

import camp
from camp.evaluation import evaluate_policy
from camp.evaluation.demos import collect_demonstrations


def busy_processes(limit: int = 8) -> list[str]:
    """The processes using the most CPU right now (``ps``), but this one."""
    try:
        out = subprocess.run(["ps", "-eo", "pid,pcpu,args", "--sort=-pcpu"], capture_output=True,
                             text=True, timeout=10).stdout.splitlines()[1:]
    except (OSError, subprocess.SubprocessError):
        return []
    mine = str(os.getpid())
    rows = [r.strip() for r in out if r.strip() and r.split()[0] != mine]
    return [r[:140] for r in rows if float(r.split()[1]) >= 5.0][:limit]


def brief_policy(task: str, obs_mode: str, folder: Path) -> Path:
    demos = folder / "demos.h5"
    collect_demonstrations(task, 5, 0, demos, obs_mode=obs_mode, progress=False)
    camp.CAMP(preset="cpu", seed=0, verbose=False, pretrain_steps=200, warmup_steps=200,
              finetune_steps=200).fit(demos).save(folder / "camp")
    return folder / "camp"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="MemoryT/MultiGoals-v0")
    ap.add_argument("--obs-mode", default="keypoints")
    ap.add_argument("--policy", default=None)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--max-steps", type=int, default=200)
    ap.add_argument("--num-envs", type=int, default=2)
    ap.add_argument("--out", default=None, help="Write the measurement as JSON here.")
    args = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        policy = Path(args.policy) if args.policy else brief_policy(args.task, args.obs_mode,
                                                                     Path(tmp))
        kw = dict(episodes=args.episodes, seed=0, obs_mode=args.obs_mode, progress=False,
                  max_episode_steps=args.max_steps)
        load_before, busy_before = os.getloadavg(), busy_processes()
        t = time.perf_counter()
        serial = evaluate_policy(str(policy), args.task, **kw)
        t_serial = time.perf_counter() - t
        t = time.perf_counter()
        vector = evaluate_policy(str(policy), args.task, num_envs=args.num_envs,
                                 threads_per_env=1, **kw)
        t_vector = time.perf_counter() - t
        load_after, busy_after = os.getloadavg(), busy_processes()
    same = [(e.seed, e.success, e.steps, e.failure) for e in serial.episodes] == \
        [(e.seed, e.success, e.steps, e.failure) for e in vector.episodes]
    steps = sum(e.steps for e in serial.episodes)
    result = {"task": args.task, "episodes": args.episodes, "env_steps": steps,
              "num_envs": args.num_envs, "serial_s": round(t_serial, 1),
              "vector_s": round(t_vector, 1), "speedup": round(t_serial / t_vector, 2),
              "same_results": same, "cpu_count": os.cpu_count(),
              "loadavg_before": [round(x, 2) for x in load_before],
              "loadavg_after": [round(x, 2) for x in load_after],
              "busy_before": busy_before, "busy_after": busy_after}
    print(f"{args.task}: {args.episodes} episodes ({steps} steps): serial {t_serial:.1f} s, "
          f"{args.num_envs} envs {t_vector:.1f} s, speed-up {t_serial / t_vector:.2f}x, "
          f"same results: {same}")
    print(f"load average before {result['loadavg_before']}, after {result['loadavg_after']} "
          f"on {os.cpu_count()} cores; other busy processes:")
    for row in busy_before:
        print(f"  {row}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
