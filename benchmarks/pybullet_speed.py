"""Steps per second of every Memory-Manip-Bench task in both simulators, in the same run.

Usage::

    python benchmarks/pybullet_speed.py [--state-steps 300] [--rgb-steps 40] [--task NAME ...] [--out speed.json]

Each task is made through ``camp.envs.make_env`` twice, as ``MemoryManip/<Task>-v0`` (ManiSkill 3,
``physx_cpu``, ``sapien_cpu`` rendering) and as ``MemoryManipBullet/<Task>-v0`` (the PyBullet
twin, TinyRenderer), and stepped with the same kind of action: the TCP's pose at reset plus a few
centimetres of smooth noise. Rates exclude resets; ``rgb`` renders both 128x128 cameras. Both
simulators run one after the other in one process with one thread, so they share the machine's
load; measurements on a shared machine are noisy. The target is the twin at least as fast as
ManiSkill in state mode.
"""

from __future__ import annotations

import json
import os
import time

import click
import numpy as np


def steps_per_second(task_id: str, obs_mode: str, steps: int, seed: int = 0) -> float:
    """Time ``steps`` steps of ``task_id`` (no resets inside the timed loop)."""
    from camp import envs

    env = envs.make_env(task_id, obs_mode=obs_mode, ignore_terminations=True, max_episode_steps=10 * steps)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    home = np.asarray(obs["proprio"], dtype=np.float64)
    offset = np.zeros(3)
    t0 = time.perf_counter()
    for _ in range(steps):
        offset = 0.9 * offset + 0.1 * rng.uniform(-0.05, 0.05, 3)
        env.step(np.r_[home[:3] + offset, home[3:6], 1.0].astype(np.float32))
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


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
    rows = []
    for name in names:
        row = {"task": name}
        for sim, ns in (("maniskill", "MemoryManip"), ("bullet", "MemoryManipBullet")):
            row[f"{sim}_state"] = steps_per_second(f"{ns}/{name}-v0", "state", state_steps)
            if rgb_steps:
                row[f"{sim}_rgb"] = steps_per_second(f"{ns}/{name}-v0", "rgb", rgb_steps)
        rows.append(row)
        print(" | ".join([name] + [f"{k} {v:.1f}" for k, v in row.items() if k != "task"]), flush=True)
    if out:
        with open(out, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
