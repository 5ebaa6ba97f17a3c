"""Steps per second of every Memory-Manip-Bench task in both simulators, in the same run.

Usage::

    python benchmarks/pybullet_speed.py [--state-steps 300] [--rgb-steps 40] [--task NAME ...] [--out speed.json]

Each task is made through ``camp.envs.make_env`` twice, as ``MemoryManip/<Task>-v1`` (ManiSkill 3,
``physx_cpu``, ``sapien_cpu`` rendering) and as ``MemoryManipBullet/<Task>-v1`` (the PyBullet
twin, TinyRenderer), and stepped with the same kind of action: the TCP's pose at reset plus a few
centimetres of smooth noise. Rates exclude resets; ``rgb`` renders both 128x128 cameras. Both
simulators run one after the other in one process with one thread, so they share the machine's
load. Each rate is given per second of wall time and per second of the process's CPU time; on a
shared machine the wall-time rates are noisy and the CPU-time rates are the comparison (the
``state_ratio_cpu`` column: twin / ManiSkill). The target is the twin at least as fast as
ManiSkill in state mode.
"""

from __future__ import annotations

import json
import os
import time

import click
import numpy as np

#: the task version both simulators implement
VERSION = 1


def steps_per_second(task_id: str, obs_mode: str, steps: int, seed: int = 0) -> tuple[float, float]:
    """Steps per second of wall time and per second of this process's CPU time, over ``steps``
    steps of ``task_id`` (no resets inside the timed loop).

    The CPU-time rate counts the work of every thread of the process and none of the waiting for
    a core, so on a shared machine it compares two simulators fairly where the wall-time rate
    mostly measures the other jobs' load.
    """
    from camp import envs

    env = envs.make_env(task_id, obs_mode=obs_mode, ignore_terminations=True, max_episode_steps=10 * steps)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    home = np.asarray(obs["proprio"], dtype=np.float64)
    offset = np.zeros(3)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        offset = 0.9 * offset + 0.1 * rng.uniform(-0.05, 0.05, 3)
        env.step(np.r_[home[:3] + offset, home[3:6], 1.0].astype(np.float32))
    rates = steps / (time.perf_counter() - t0), steps / max(time.process_time() - c0, 1e-9)
    env.close()
    return rates


@click.command()
@click.option("--state-steps", default=300, show_default=True)
@click.option("--rgb-steps", default=40, show_default=True, help="0 skips the rgb mode")
@click.option("--task", "tasks", multiple=True, help="task name(s) such as StackLego; default: every twin")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="write the results as JSON")
def main(state_steps: int, rgb_steps: int, tasks: tuple, out: str | None) -> None:
    """Measure both simulators on every task the twin has."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    import pybullet_franka

    names = tasks or tuple(t.split("/")[1].split("-")[0] for t in pybullet_franka.TASK_IDS)
    for task_id in pybullet_franka.TASK_IDS:
        if not task_id.endswith(f"-v{VERSION}"):
            raise RuntimeError(f"{task_id} is not version {VERSION}: update VERSION in this script")
    rows = []
    for name in names:
        row = {"task": name}
        for sim, ns in (("maniskill", "MemoryManip"), ("bullet", "MemoryManipBullet")):
            task_id = f"{ns}/{name}-v{VERSION}"
            row[f"{sim}_state"], row[f"{sim}_state_cpu"] = steps_per_second(task_id, "state", state_steps)
            if rgb_steps:
                row[f"{sim}_rgb"], row[f"{sim}_rgb_cpu"] = steps_per_second(task_id, "rgb", rgb_steps)
        row["state_ratio_cpu"] = row["bullet_state_cpu"] / row["maniskill_state_cpu"]
        rows.append(row)
        print(" | ".join([name] + [f"{k} {v:.2f}" if "ratio" in k else f"{k} {v:.1f}"
                                   for k, v in row.items() if k != "task"]), flush=True)
    if out:
        with open(out, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
