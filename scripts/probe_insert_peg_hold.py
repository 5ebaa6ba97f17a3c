"""Probe-Insert: how does a policy hold the peg, and does it get it over a hole and down?

Probe-Insert's first move needs no memory (pick the peg, lower it into any hole), so its
failures before the first probe are manipulation. For each evaluation seed this rolls the
policy out for the episode and records, from the simulator: the peg's tilt from vertical while
it is lifted (the hole leaves 5.5 mm of clearance around the 2 cm peg), how far off the nearest
hole's centre the peg's xy comes while its lower end is within 2 cm of the rim, and how deep
below the rim its lower end gets over a hole's opening (a shallow hole's floor is 2.5 cm down,
the deep one's 6 cm); and where the fingers hold the peg when it first leaves the table (the
TCP's height above the peg's lower end, and its xy distance from the peg's axis), and the
hand's own tilt from pointing straight down while the peg is lifted. The peg's tilt is also
taken, with its xy miss, when its lower end first comes within 2 cm of the rim with its axis
within a hole's width of a hole's centre, before it can touch the rim: a tilt that is there
already is the grasp's, not the rim's.

    python scripts/probe_insert_peg_hold.py --policy runs/<model> --episodes 20 [--out hold.json]

``--policy expert`` measures the scripted expert.
"""

from __future__ import annotations

import json
from typing import Any

import click
import numpy as np

TASK = "MemoryManip/ProbeInsert-v1"
FIRST_SEED = 1_000_000  # the bench's evaluation seeds of a training seed 0 model


def tilt_deg(q_wxyz: np.ndarray) -> float:
    """Angle between the peg's long axis and the world vertical, in degrees."""
    w, x, y, z = q_wxyz
    return float(np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))))


def peg_hold(policy: Any, env: Any, seeds: range, max_steps: int = 450) -> list[dict]:
    """Per seed (the module docstring says what each figure is): grip height and offset, the
    peg's and the hand's tilt while lifted, tilt and xy miss as it first comes down over a hole,
    its closest approach to a hole centre near the rim, its depth over a hole, success."""
    from memory_manip import probe_insert as D

    rows = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset(seed=seed)
        base = env.unwrapped.base_env
        ep = base.episode
        tilts, near_rim_miss, lowest, success = [], [], np.inf, False
        grip = {"grip_height_cm": None, "grip_offset_cm": None}
        hand_tilts: list[float] = []
        tilt_at_rim = miss_at_rim = None
        for _ in range(max_steps):
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            pose = base.peg_pose()
            bottom = D.peg_bottom(pose[:3])
            if bottom > 0.02:  # off the table: lifted
                if not tilts:  # where the fingers hold it, at the first lifted step
                    tcp = base.agent.tcp.pose.p.numpy().reshape(-1)[:3]
                    grip = {"grip_height_cm": 100 * float(tcp[2] - bottom),
                            "grip_offset_cm": 100 * float(np.linalg.norm(tcp[:2] - pose[:2]))}
                tilts.append(tilt_deg(pose[3:7]))
                # the hand's approach axis from straight down (its z points down at rest)
                hand_tilts.append(180.0 - tilt_deg(base.agent.tcp.pose.q.numpy().reshape(-1)))
            if tilts:  # once lifted, how it comes down at the fixture
                above_rim = bottom - D.FIXTURE_TOP
                miss = min(float(np.linalg.norm(pose[:2] - D.hole_xy(ep, k)))
                           for k in range(D.N_HOLES))
                if above_rim < 0.02:
                    if tilt_at_rim is None and miss < 2 * D.HOLE_HALF:
                        # coming down over the holes, before any contact with the rim
                        tilt_at_rim, miss_at_rim = tilt_deg(pose[3:7]), 100 * miss
                    near_rim_miss.append(miss)
                if miss < D.HOLE_HALF:  # over a hole's opening: how far down it went
                    lowest = min(lowest, above_rim)
            success = success or bool(np.asarray(info.get("success", False)).any())
            if terminated or truncated:
                break
        rows.append({"seed": seed, "success": success,
                     "tilt_max_deg": max(tilts) if tilts else None,
                     "tilt_median_deg": float(np.median(tilts)) if tilts else None,
                     "hand_tilt_max_deg": max(hand_tilts) if hand_tilts else None,
                     "tilt_at_rim_deg": tilt_at_rim, "miss_at_rim_cm": miss_at_rim,
                     "hole_miss_cm": 100 * min(near_rim_miss) if near_rim_miss else None,
                     "lowest_below_rim_cm": None if lowest == np.inf else -100 * float(lowest),
                     **grip})
    return rows


def _median(rows: list[dict], key: str) -> float | None:
    return float(np.median([r[key] for r in rows])) if rows else None


def summarize(rows: list[dict]) -> dict[str, Any]:
    """Medians over the episodes that lifted the peg / came near the rim / came down over a
    hole, and counts."""
    lifted = [r for r in rows if r["tilt_max_deg"] is not None]
    near = [r for r in rows if r["hole_miss_cm"] is not None]
    over = [r for r in rows if r["tilt_at_rim_deg"] is not None]
    return {"episodes": len(rows), "success": sum(r["success"] for r in rows),
            "lifted": len(lifted),
            "tilt_max_median_deg": _median(lifted, "tilt_max_deg"),
            "tilted_over_5deg": sum(r["tilt_max_deg"] > 5 for r in lifted),
            "hand_tilt_max_median_deg": _median(lifted, "hand_tilt_max_deg"),
            "grip_height_median_cm": _median(lifted, "grip_height_cm"),
            "grip_offset_median_cm": _median(lifted, "grip_offset_cm"),
            "near_rim": len(near),
            "hole_miss_median_cm": _median(near, "hole_miss_cm"),
            "came_down_over_a_hole": len(over),
            "tilt_at_rim_median_deg": _median(over, "tilt_at_rim_deg"),
            "miss_at_rim_median_cm": _median(over, "miss_at_rim_cm"),
            "entered_a_hole": sum((r["lowest_below_rim_cm"] or 0) > 1.0 for r in rows),
            "reached_a_floor": sum((r["lowest_below_rim_cm"] or 0) > 2.0 for r in rows)}


@click.command()
@click.option("--policy", required=True, help="A saved policy's folder, or 'expert'.")
@click.option("--episodes", type=int, default=20, show_default=True)
@click.option("--first-seed", type=int, default=FIRST_SEED, show_default=True)
@click.option("--out", default=None, help="Write the per-seed rows and the summary here (.json).")
def main(policy, episodes, first_seed, out):
    from camp.evaluation.demos import measure_rollouts

    rows = measure_rollouts(TASK, policy, range(first_seed, first_seed + episodes), peg_hold)
    summary = summarize(rows)
    click.echo(json.dumps(summary))
    if out:
        with open(out, "w") as f:
            json.dump({"policy": policy, "summary": summary, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
