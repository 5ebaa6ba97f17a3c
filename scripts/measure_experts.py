"""Measure the Memory-T-Bench experts' success rates (the table in the report).

Usage::

    python scripts/measure_experts.py --seeds 100            # all five tasks, seeds 0..99
    python scripts/measure_experts.py --tasks MemoryT/PushT-v0 --seeds 20 --out runs/experts.json

Each episode: ``env.reset(seed=s)``, ``expert.reset()``, expert actions until the episode ends
(termination or the registered time limit). Prints a markdown table with the success rate, the
failure modes seen and the mean length of successful episodes.
"""

from __future__ import annotations

import argparse
import collections
import json
import time

import numpy as np
from tqdm import tqdm

import pusht_tasks


def run_task(task_id: str, seeds, quiet: bool = False) -> dict:
    """Roll out the expert on ``seeds``; return counts and lengths."""
    env = pusht_tasks.make_env(task_id)
    expert = pusht_tasks.make_expert(env)
    ok, lengths, failures = [], [], collections.Counter()
    t0 = time.perf_counter()
    for s in tqdm(seeds, desc=task_id, disable=quiet):
        obs, info = env.reset(seed=int(s))
        expert.reset()
        n = 0
        while True:
            obs, _, term, trunc, info = env.step(expert.act(obs, info))
            n += 1
            if term or trunc:
                break
        ok.append(bool(info["is_success"]))
        if info["is_success"]:
            lengths.append(n)
        else:
            failures[info["failure"] or "timeout"] += 1
    return {"task": task_id, "episodes": len(ok), "successes": int(sum(ok)),
            "success_rate": float(np.mean(ok)), "failures": dict(failures),
            "mean_success_length": float(np.mean(lengths)) if lengths else None,
            "max_success_length": int(max(lengths)) if lengths else None,
            "max_episode_steps": env.spec.max_episode_steps,
            "seconds": time.perf_counter() - t0}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="*", default=list(pusht_tasks.TASK_IDS))
    p.add_argument("--seeds", type=int, default=100, help="seeds 0..N-1")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write the results as JSON here")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    rows = [run_task(t, seeds, args.quiet) for t in args.tasks]
    print("| task | success | failures | mean / max length (success) | limit | time |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        ml = (f"{r['mean_success_length']:.0f} / {r['max_success_length']}"
              if r["mean_success_length"] else "-")
        print(f"| {r['task']} | {r['successes']}/{r['episodes']} ({100 * r['success_rate']:.0f}%) "
              f"| {r['failures'] or '-'} | {ml} | {r['max_episode_steps']} | {r['seconds']:.0f} s |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
