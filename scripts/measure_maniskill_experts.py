"""Measure the Memory-Manip-Bench experts' success rates (state mode, consecutive seeds).

Usage::

    python scripts/measure_maniskill_experts.py --episodes 100 --seed 0 [--out results.json]
    python scripts/measure_maniskill_experts.py --sim bullet --episodes 100 --seed 0   # the PyBullet twin

Prints one line per task: successes / episodes, failures by failure mode, mean episode length
and wall time. Seeds are ``seed, seed + 1, ...`` for every task, so the numbers reproduce.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter

import click
import numpy as np
from tqdm import tqdm


def measure(task_id: str, episodes: int, seed: int, quiet: bool = False) -> dict:
    """Run the expert on ``episodes`` seeds; return the tally."""
    from camp import envs

    env = envs.make_env(task_id, obs_mode="state")
    expert = envs.make_expert(env, task_id)
    succ, lengths, fails, failed_seeds = 0, [], Counter(), []
    t0 = time.perf_counter()
    for s in tqdm(range(seed, seed + episodes), desc=task_id, disable=quiet):
        obs, info = env.reset(seed=s)
        expert.reset()
        while True:
            obs, _, term, trunc, info = env.step(expert.act(obs, info))
            if term or trunc:
                break
        lengths.append(info["elapsed_steps"])
        if info["is_success"]:
            succ += 1
        else:
            fails[info["failure"] or ("timeout" if trunc else "other")] += 1
            failed_seeds.append(s)
    env.close()
    return {"task": task_id, "episodes": episodes, "successes": succ, "success_rate": succ / episodes,
            "failures": dict(fails), "failed_seeds": failed_seeds, "mean_length": float(np.mean(lengths)),
            "wall_s": time.perf_counter() - t0}


@click.command()
@click.option("--episodes", default=100, show_default=True)
@click.option("--seed", default=0, show_default=True)
@click.option("--task", "tasks", multiple=True, help="task id(s); default: all of --sim")
@click.option("--sim", type=click.Choice(["maniskill", "bullet"]), default="maniskill", show_default=True,
              help="ManiSkill's tasks or their PyBullet twins")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="write the results as JSON")
@click.option("--quiet", is_flag=True)
def main(episodes: int, seed: int, tasks: tuple, sim: str, out: str | None, quiet: bool) -> None:
    """Measure every Memory-Manip-Bench expert."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    import importlib

    pkg = importlib.import_module("maniskill_tasks" if sim == "maniskill" else "pybullet_franka")
    results = [measure(t, episodes, seed, quiet) for t in (tasks or pkg.TASK_IDS)]
    for r in results:
        print(f"{r['task']}: {r['successes']}/{r['episodes']} ({100 * r['success_rate']:.0f}%), "
              f"failures {r['failures']}, mean length {r['mean_length']:.0f} steps, {r['wall_s']:.0f} s")
    if out:
        with open(out, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
