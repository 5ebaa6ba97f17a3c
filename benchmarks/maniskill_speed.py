"""Steps per second of the Memory-Manip-Bench tasks beside ManiSkill's stock PickCube-v1.

Usage::

    python benchmarks/maniskill_speed.py [--state-steps 300] [--rgb-steps 40] [--collect 100] [--task ID ...] [--out speed.json]

Every env is made the same way (``physx_cpu``, ``sapien_cpu`` rendering, ``pd_ee_pose``, the
Panda with its wrist camera, so ``rgb`` renders two 128x128 cameras everywhere) and stepped with
the same kind of action: the TCP's home pose plus a few centimetres of noise. Rates exclude
resets. The target is at least half of PickCube's rate in each mode. ``--collect N`` also times
``camp.evaluation.demos.collect_demonstrations`` for N demonstrations per task (state mode, fast on CPU;
images are re-rendered on replay). Measurements on a shared machine are noisy.
"""

from __future__ import annotations

import json
import os
import tempfile
import time

import click
import numpy as np

STOCK = "PickCube-v1"


def _make_raw(env_id: str, obs_mode: str):
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401

    import maniskill_tasks  # noqa: F401

    return gym.make(env_id, obs_mode=obs_mode, control_mode="pd_ee_pose", sim_backend="physx_cpu",
                    render_backend="sapien_cpu", robot_uids="panda_wristcam", reward_mode="sparse").unwrapped


def steps_per_second(env_id: str, obs_mode: str, steps: int, adapter: bool, seed: int = 0) -> float:
    """Time ``steps`` steps (no resets inside the timed loop) of the raw ManiSkill env or our adapter."""
    rng = np.random.default_rng(seed)
    home = np.array([0.615, 0.0, 0.17, np.pi, 0.0, 0.0, 1.0], dtype=np.float32)
    if adapter:
        import maniskill_tasks

        env = maniskill_tasks.make_env(env_id, obs_mode=obs_mode, ignore_terminations=True,
                                       max_episode_steps=10 * steps)
        env.reset(seed=seed)
    else:
        env = _make_raw(env_id, obs_mode)
        env.reset(seed=seed)
    actions = [home + np.concatenate([rng.uniform(-0.03, 0.03, 3), np.zeros(3), [rng.choice([-2.0, 0.0])]]).astype(np.float32)
               for _ in range(steps)]
    env.step(actions[0])  # warm-up (first render allocates)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


@click.command()
@click.option("--state-steps", default=300, show_default=True)
@click.option("--rgb-steps", default=40, show_default=True)
@click.option("--collect", "collect_n", default=100, show_default=True, help="demos per task to time (0: skip)")
@click.option("--task", "tasks", multiple=True, help="task id(s) to measure; default: all of maniskill_tasks.TASK_IDS")
@click.option("--out", type=click.Path(dir_okay=False), default=None)
def main(state_steps: int, rgb_steps: int, collect_n: int, tasks: tuple, out: str | None) -> None:
    """Measure and print the table."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    import maniskill_tasks

    task_ids = tuple(tasks) or maniskill_tasks.TASK_IDS
    rows = []
    for mode, n in (("state", state_steps), ("rgb", rgb_steps)):
        stock = steps_per_second(STOCK, mode, n, adapter=False)
        rows.append({"task": STOCK, "mode": mode, "raw_steps_per_s": stock, "adapter_steps_per_s": None})
        for t in task_ids:
            raw = steps_per_second(t, mode, n, adapter=False)
            ad = steps_per_second(t, mode, n, adapter=True)
            rows.append({"task": t, "mode": mode, "raw_steps_per_s": raw, "adapter_steps_per_s": ad,
                         "ratio_to_stock": raw / stock})
    print(f"{'task':28s} {'mode':6s} {'raw steps/s':>12s} {'adapter':>9s} {'vs PickCube':>12s}")
    for r in rows:
        ad = f"{r['adapter_steps_per_s']:9.1f}" if r["adapter_steps_per_s"] else f"{'-':>9s}"
        ratio = f"{r['ratio_to_stock']:12.2f}" if "ratio_to_stock" in r else f"{'-':>12s}"
        print(f"{r['task']:28s} {r['mode']:6s} {r['raw_steps_per_s']:12.1f} {ad} {ratio}")
    collect = []
    if collect_n:
        from camp.evaluation.demos import collect_demonstrations

        for t in task_ids:
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                s = collect_demonstrations(t, collect_n, 0, os.path.join(d, "demos.h5"), progress=False)
                dt = time.perf_counter() - t0
            collect.append({"task": t, "demos": collect_n, "attempts": s.attempts, "seconds": dt})
            print(f"collect {collect_n} demos of {t}: {dt:.0f} s ({s.attempts} attempts)")
    if out:
        with open(out, "w") as f:
            json.dump({"steps": rows, "collect": collect}, f, indent=2)


if __name__ == "__main__":
    main()
