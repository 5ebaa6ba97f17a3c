"""How many of a Memory-T policy's failed evaluation episodes end with the block at rest.

    python scripts/stalled_pushing.py --policy runs/mt_FindTrack/models/MemoryT_FindTrack-v1__act__320__s0 \
        --task MemoryT/FindTrack-v1 --out stalls_act.json

An evaluation's failure kinds say how an episode ended (a repeated goal, a retried track) and
``time-out`` otherwise; this splits the time-outs into a policy still pushing and one that has
stopped: *at rest* means every block's centre of gravity moved less than ``--tol`` px over the
last ``--window`` steps of a failed episode (the pusher may still dither there: its range is
recorded). The episodes use the evaluation seeds of ``camp-cli eval --seed S`` (1,000,000 + S + i;
the bench passes a model's training seed as S) and its sampling-noise key, so their outcomes
are the committed evaluation's.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

WINDOW, TOL = 150, 2.0


def at_rest(trail: np.ndarray, window: int = WINDOW, tol: float = TOL) -> bool:
    """Whether the blocks (columns 2.. of ``trail``: x, y per block) stayed within ``tol`` px
    over the last ``window`` steps."""
    last = trail[-window:, 2:]
    return bool(np.ptp(last, axis=0).max() < tol)


def pusher_range(trail: np.ndarray, window: int = WINDOW) -> float:
    """How far the pusher ranged (px, the larger axis) over the last ``window`` steps."""
    return float(np.ptp(trail[-window:, :2], axis=0).max())


def record(policy: str, task: str, episodes: int, seed: int = 0, window: int = WINDOW,
           tol: float = TOL) -> dict:
    """Per evaluation episode: its outcome, whether it ended at rest, the pusher's range then
    and the final block poses (to check against the committed evaluation)."""
    import camp
    from camp import envs
    from camp.evaluation.memory_probe import act_until_done, fresh_state
    from camp.evaluation.rollouts import EVAL_SEED_OFFSET

    est = camp.load(policy)
    env = envs.make_env(task, obs_mode="keypoints")
    rows = []
    try:
        for i in range(episodes):
            ep_seed = EVAL_SEED_OFFSET + seed + i
            obs, _ = env.reset(seed=ep_seed)
            state = fresh_state(est, ep_seed)
            trail: list[np.ndarray] = []
            sim = env.unwrapped.sim

            def positions(_env) -> None:
                trail.append(np.r_[sim.agent_pos(),
                                   *[sim.block_cog(b) for b in range(len(sim.blocks))]])

            outcome = act_until_done(est, env, obs, state, 10_000, positions)
            t = np.array(trail)
            rows.append({"seed": ep_seed, "outcome": outcome, "steps": len(t),
                         "at_rest": outcome != "success" and at_rest(t, window, tol),
                         "pusher_range": pusher_range(t, window),
                         "final_block_poses": [list(sim.block_pose(b))
                                               for b in range(len(sim.blocks))]})
    finally:
        env.close()
    return {"policy": policy, "task": task, "eval_seed": seed, "window": window, "tol": tol,
            "episodes": rows}


def summarize(rec: dict) -> dict:
    rest = [e for e in rec["episodes"] if e["at_rest"]]
    return {"policy": rec["policy"], "episodes": len(rec["episodes"]), "at_rest": len(rest),
            "pusher_range_at_rest_median": (float(np.median([e["pusher_range"] for e in rest]))
                                            if rest else None),
            "outcomes": dict(Counter(e["outcome"] for e in rec["episodes"]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", required=True, help="a saved Memory-T model folder")
    ap.add_argument("--task", required=True, help="for example MemoryT/FindTrack-v1")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0, help="as camp-cli eval --seed (the bench: "
                    "the model's training seed)")
    ap.add_argument("--window", type=int, default=WINDOW, help="last steps looked at")
    ap.add_argument("--tol", type=float, default=TOL, help="px a block may move and be at rest")
    ap.add_argument("--out", type=Path, help="where to write the record (JSON)")
    args = ap.parse_args()
    rec = record(args.policy, args.task, args.episodes, args.seed, args.window, args.tol)
    rec["summary"] = summarize(rec)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rec, indent=1))
    print(json.dumps(rec["summary"]))


if __name__ == "__main__":
    main()
