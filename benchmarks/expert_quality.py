"""How good are the Memory-T-Bench experts as demonstrators? One table per task.

For each task and a seed range: success clean and with AR(1) execution noise of 5, 10 and
20 px (the expert replans from the real state; only its executed targets are off), the chunk
disagreement at near-identical states of different clean episodes, mean and 95th-percentile
length of the clean successes against the step limit, the share of states with a T within 40 px
of a wall, and how smoothly the targets move. The gates (``--check`` makes them the exit code):
clean success >= 97%, >= 90% under 10 px of noise, chunk disagreement <= 15 px, p95 length <=
two thirds of the step limit.

    python benchmarks/expert_quality.py --seeds 100 --first-seed 1000 --workers 2
    python benchmarks/expert_quality.py --tasks MemoryT/PushT-v0 --seeds 40 --noise 0 10

Measures: :mod:`camp.evaluation.expert_quality`. Costs about 1-3 s per episode on one core.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

GATES = {"clean": 0.97, "noise10": 0.90, "chunk": 15.0, "p95_fraction": 2.0 / 3.0}


def _episode(args):
    from camp.evaluation.expert_quality import run_expert

    task, seed, noise = args
    ep = run_expert(task, seed, noise)
    return task, seed, noise, ep


def measure_task(task, seeds, noises, pool=None, quiet: bool = False) -> dict:
    """Run every (seed, noise) episode of ``task`` and summarize them in a row."""
    import pusht_tasks
    from tqdm import tqdm

    from camp.evaluation.expert_quality import chunk_disagreement, smoothness
    from camp.evaluation.rollouts import wilson_interval

    jobs = [(task, s, n) for n in noises for s in seeds]
    t0 = time.perf_counter()
    it = pool.map(_episode, jobs, chunksize=2) if pool is not None else map(_episode, jobs)
    runs = {(n, s): ep for _, s, n, ep in tqdm(it, total=len(jobs), desc=task, disable=quiet)}
    limit = pusht_tasks.make_env(task).spec.max_episode_steps
    row = {"task": task, "seeds": [int(seeds[0]), int(seeds[-1])], "step_limit": limit}
    for n in noises:
        eps = [runs[(n, s)] for s in seeds]
        k = sum(e.success for e in eps)
        fails: dict[str, int] = {}
        for e in eps:
            if not e.success:
                fails[e.failure or "timeout"] = fails.get(e.failure or "timeout", 0) + 1
        row[f"noise{n:g}"] = {"success": k / len(eps), "ci": list(wilson_interval(k, len(eps))),
                              "failures": fails,
                              "failed_seeds": [int(s) for s, e in zip(seeds, eps) if not e.success]}
    clean = [runs[(noises[0], s)] for s in seeds]
    lengths = [e.length for e in clean if e.success]
    row["mean_length"] = float(np.mean(lengths)) if lengths else None
    row["p95_length"] = float(np.percentile(lengths, 95)) if lengths else None
    row["near_wall_share"] = float(np.mean(np.concatenate([e.near_wall for e in clean])))
    ok = [e for e in clean if e.success]
    row.update(chunk_disagreement([e.obs for e in ok], [e.actions for e in ok]))
    row.update(smoothness([e.actions for e in ok], [e.obs for e in ok]))
    row["cpu_seconds"] = time.perf_counter() - t0
    return row


def gates(row: dict) -> dict[str, bool]:
    """Which of the issue's gates the row meets (None where not measured)."""
    g = {"clean >= 97%": row["noise0"]["success"] >= GATES["clean"] if "noise0" in row else None,
         "10 px noise >= 90%": (row["noise10"]["success"] >= GATES["noise10"]
                                if "noise10" in row else None),
         "chunk <= 15 px": row["chunk_disagreement"] <= GATES["chunk"],
         "p95 <= 2/3 limit": (row["p95_length"] is not None
                              and row["p95_length"] <= GATES["p95_fraction"] * row["step_limit"])}
    return g


def table(results: dict, noises) -> str:
    """Markdown table of :func:`measure`'s results."""
    head = ["task"] + [f"success {'clean' if n == 0 else f'{n:g} px'}" for n in noises] + [
        "chunk disagreement (px)", "mean / p95 length (limit)", "near wall", "target jump / lead (px)",
        "gates"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task, r in results.items():
        cells = [f"`{task}`"]
        for n in noises:
            c = r[f"noise{n:g}"]
            cells.append(f"{100 * c['success']:.0f}% [{100 * c['ci'][0]:.0f}, {100 * c['ci'][1]:.0f}]")
        cells.append(f"{r['chunk_disagreement']:.1f}")
        cells.append(f"{r['mean_length']:.0f} / {r['p95_length']:.0f} ({r['step_limit']})")
        cells.append(f"{100 * r['near_wall_share']:.1f}%")
        cells.append(f"{r['median_jump']:.0f} / {r['median_lead']:.0f}")
        g = gates(r)
        cells.append(", ".join(f"{k} {'ok' if v else 'NO'}" for k, v in g.items() if v is not None))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    import pusht_tasks

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="*", default=list(pusht_tasks.TASK_IDS))
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--first-seed", type=int, default=1000,
                   help="first seed (default 1000: seeds the tests do not use)")
    p.add_argument("--noise", type=float, nargs="*", default=[0.0, 5.0, 10.0, 20.0],
                   help="execution noise levels in px (the first is the one lengths use)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default=None, help="write the results as JSON here")
    p.add_argument("--check", action="store_true", help="exit 1 unless every gate holds")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    results: dict = {}
    t0 = time.perf_counter()
    pool = ProcessPoolExecutor(args.workers) if args.workers > 1 else None
    try:
        for task in args.tasks:  # one row at a time, written as it is done
            results[task] = measure_task(task, seeds, args.noise, pool, args.quiet)
            print(table({task: results[task]}, args.noise).splitlines()[-1], flush=True)
            if args.out:
                with open(args.out, "w") as f:
                    json.dump(results, f, indent=2)
    finally:
        if pool is not None:
            pool.shutdown()
    print()
    print(table(results, args.noise))
    print(f"\n{len(seeds)} seeds from {seeds[0]}, {(time.perf_counter() - t0) / 60:.1f} min")
    if args.check:
        bad = [t for t, r in results.items()
               if not all(v for v in gates(r).values() if v is not None)]
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
