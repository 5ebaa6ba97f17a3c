"""Block-Swap: where does a policy close its gripper first, against the cube it should pick?

The first move of Block-Swap needs no memory (both cubes are in view; the cube on A, towards -y,
goes to the buffer), so its precision is what a policy reads off the scene. For each evaluation
seed this rolls the policy out until its first gripper-close command and records the TCP's
world xy there and the cube on A's. Reported: the slope of grasp position against cube position
per axis (1: the grasp follows the cube; 0: it goes to the same place whatever the layout), the
median distance and how many grasps land within 1.5 cm (the 4 cm cube fits an 8 cm opening).

    python scripts/block_swap_first_grasp.py --policy runs/<model> --episodes 20 [--out grasps.json]

``--policy expert`` measures the scripted expert (slope 1, error under a millimetre).
"""

from __future__ import annotations

import json
from typing import Any

import click
import numpy as np

TASK = "MemoryManip/BlockSwap-v1"
FIRST_SEED = 1_000_001  # the bench's evaluation seeds of a training seed 1 model


def first_grasps(policy: Any, env: Any, seeds: range, max_steps: int = 300) -> list[dict]:
    """Per seed: the step of the first close command, the TCP's and both cubes' world xyz."""
    rows = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset(seed=seed)
        base = env.unwrapped.base_env
        on_a = "red" if base.episode.red_on_a else "blue"
        row: dict[str, Any] = {"seed": seed, "step": None}
        for t in range(max_steps):
            action = policy.act(obs)
            obs, _, terminated, truncated, _ = env.step(action)
            if action[6] < 0:  # the gripper command closes
                red, blue = base.cube_poses()
                a, b = (red, blue) if on_a == "red" else (blue, red)
                tcp = base.agent.tcp.pose.p.numpy().reshape(-1)[:3]
                row.update(step=t, tcp=tcp.tolist(), cube_a=a[:3].tolist(), cube_b=b[:3].tolist(),
                           error_cm=float(100 * np.linalg.norm(tcp[:2] - a[:2])))
                break
            if terminated or truncated:
                break
        rows.append(row)
    return rows


def summarize(rows: list[dict]) -> dict[str, Any]:
    """Slopes of grasp against cube position (x, y), median error, grasps within 1.5 cm."""
    done = [r for r in rows if r["step"] is not None]
    if len(done) < 2:
        return {"grasps": len(done), "episodes": len(rows)}
    tcp = np.array([r["tcp"][:2] for r in done])
    cube = np.array([r["cube_a"][:2] for r in done])
    err = np.array([r["error_cm"] for r in done])
    return {"grasps": len(done), "episodes": len(rows),
            "slope_xy": [float(np.polyfit(cube[:, i], tcp[:, i], 1)[0]) for i in (0, 1)],
            "median_error_cm": float(np.median(err)), "within_1p5cm": int((err < 1.5).sum())}


@click.command()
@click.option("--policy", required=True, help="A saved policy's folder, or 'expert'.")
@click.option("--episodes", type=int, default=20, show_default=True)
@click.option("--first-seed", type=int, default=FIRST_SEED, show_default=True)
@click.option("--out", default=None, help="Write the per-seed rows and the summary here (.json).")
def main(policy, episodes, first_seed, out):
    from camp.evaluation.demos import measure_rollouts

    rows = measure_rollouts(TASK, policy, range(first_seed, first_seed + episodes), first_grasps)
    summary = summarize(rows)
    click.echo(json.dumps(summary))
    if out:
        with open(out, "w") as f:
            json.dump({"policy": policy, "summary": summary, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
