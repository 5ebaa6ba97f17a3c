"""How much of a Swap task needs the memory of *where* the blocks started.

Runs the scripted Swap expert twice on the same seeds: aiming at the true starting places (the
task's targets), and aiming at the nominal slot centres instead (the places without their
per-episode jitter of up to 25 px per axis). The second expert still knows the phase and which
side each block started on; it has only forgotten the jitter. Its success rate is what a policy
whose memory holds the sides but not the jitter could reach at best with the expert's pushing,
so ``true - nominal`` is the share of the task that needs the jitter remembered.

    python scripts/swap_nominal_aim.py --task MemoryT/SwapDirect-v0 --episodes 100 \\
        --out docs/results/memory_t_chunk/swap_nominal_aim_SwapDirect-v0.json

About 7 s of one core per episode and aim.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

import pusht_tasks
from camp.evaluation.rollouts import difference_interval, wilson_interval
from pusht_tasks.experts import make_expert
from pusht_tasks.swap_direct import SLOT_CENTERS

SEED_BASE = 2_000_000  # evaluation seeds of no other run


def aim_at_nominal(env) -> None:
    """Make ``env.privileged_info()`` report the un-jittered slot centres as the targets (and
    the errors against them), which is all the Swap expert reads of where the blocks started.
    The env's own success test still uses the true places."""
    u = env.unwrapped
    # the class's method, so that patching again after the next reset does not nest wrappers
    real = type(u).privileged_info.__get__(u)
    # block i's target is the other block's start: the nominal centre of the other slot
    nominal = np.array(SLOT_CENTERS, float)[real()["assignment"]][::-1]

    def nominal_info() -> dict:
        info = real()
        info["targets"] = nominal.copy()
        info["errors"] = np.array([math.hypot(*(np.array(u.sim.block_cog(k)) - nominal[k]))
                                   for k in range(2)])
        return info

    u.privileged_info = nominal_info


def run(task: str, episodes: int, nominal: bool) -> list[bool]:
    """Expert successes on seeds ``SEED_BASE + i``, aiming at the true or the nominal places."""
    env = pusht_tasks.make_env(task, obs_mode="keypoints")
    wins = []
    for i in tqdm(range(episodes), desc=f"{task} aim={'nominal' if nominal else 'true'}"):
        seed = SEED_BASE + i
        obs, info = env.reset(seed=seed)
        if nominal:
            aim_at_nominal(env)
        expert = make_expert(env)
        expert.reset(seed=seed)
        success = done = False
        while not done:
            obs, _, term, trunc, info = env.step(expert.act(obs, info))
            done = term or trunc
            success = success or bool(term)
        wins.append(success)
    env.close()
    return wins


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="MemoryT/SwapDirect-v0",
                    choices=["MemoryT/SwapDirect-v0", "MemoryT/SwapShuffle-v0"])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    result = {"task": args.task, "episodes": args.episodes,
              "seeds": [SEED_BASE, SEED_BASE + args.episodes - 1]}
    for aim in ("true", "nominal"):
        wins = run(args.task, args.episodes, aim == "nominal")
        result[aim] = {"successes": int(sum(wins)), "rate": sum(wins) / len(wins),
                       "ci95": list(wilson_interval(int(sum(wins)), len(wins))),
                       "per_seed": [bool(w) for w in wins]}
        print(f"aim {aim}: {sum(wins)}/{len(wins)}", flush=True)
    t, n = result["true"]["successes"], result["nominal"]["successes"]
    result["true_minus_nominal_ci95"] = list(difference_interval(t, args.episodes, n,
                                                                 args.episodes))
    lo, hi = result["true_minus_nominal_ci95"]
    print(f"{args.task}: true places {t}/{args.episodes}, nominal centres {n}/{args.episodes}, "
          f"difference {100 * (t - n) / args.episodes:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}]")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
