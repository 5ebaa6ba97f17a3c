"""How deep into each Multi-Goals region does the T go, in the demonstrations and in a policy's
own episodes? And how many of the policy's failures follow a near miss?

A region counts as done when the T's centre of gravity comes within 30 px of its centre. An
expert that leaves a region as soon as it counts teaches a policy to stop about on that line; a
policy a few px short then leaves a region that is not done and must come back to it, which
reads as a memory failure (a repeated goal) or a time-out although the memory did its job.

For the demonstrations: the closest approach to each region other than the last one finished
(the episode ends there). For the policy (evaluation seeds, as ``camp-cli eval`` uses them): the
closest approach to every region, the outcome, and whether a region was missed by at most
``--near`` px beyond the line.

    python scripts/multigoals_depth.py --demos RUN/demos/MemoryT_MultiGoals-v0__keypoints__320.h5 \
        --model RUN/models/MemoryT_MultiGoals-v0__camp__320__s0 --episodes 50
"""

from __future__ import annotations

import argparse
import math
from collections import Counter

import numpy as np

from camp import envs
from camp.data import load_dataset
from camp.evaluation import EVAL_SEED_OFFSET
from pusht_tasks.multi_goals import DONE_RADIUS, REGION_CENTERS

TASK = "MemoryT/MultiGoals-v0"


def _distances(env) -> list[float]:
    cx, cy = env.unwrapped.sim.block_cog(0)
    return [math.hypot(cx - x, cy - y) for x, y in REGION_CENTERS]


def demo_depths(path: str, episodes: int) -> np.ndarray:
    """Closest approach to each region but the last one finished, over the first demos."""
    ds = load_dataset(path, episodes=episodes)
    src = ds.meta.get("source", {})
    env = envs.make_env(TASK, obs_mode=src.get("obs_mode", "keypoints"))
    out = []
    for ep in ds:
        env.reset(seed=ep.seed)
        d = []
        for a in ep.actions:
            env.step(a)
            d.append(_distances(env))
        d = np.asarray(d)
        finished_at = [int(np.argmax(d[:, i] < DONE_RADIUS)) for i in range(3)]
        last = int(np.argmax(finished_at))
        out += [d[:, i].min() for i in range(3) if i != last]
    env.close()
    return np.asarray(out)


def policy_depths(model: str, episodes: int, obs_mode: str, seed: int,
                  max_steps: int | None = None) -> list[dict]:
    from camp.base import load

    policy = load(model).as_policy()
    env = envs.make_env(TASK, obs_mode=obs_mode,
                        **({"max_episode_steps": max_steps} if max_steps else {}))
    rows = []
    for i in range(episodes):
        s = EVAL_SEED_OFFSET + seed + i
        policy.reset(seed=s)
        obs, info = env.reset(seed=s)
        closest = np.full(3, np.inf)
        finished: list[int] = []  # regions in the order they were done
        while True:
            obs, _, term, trunc, info = env.step(policy.act(obs))
            d = _distances(env)
            closest = np.minimum(closest, d)
            done = env.unwrapped.privileged_info()["done"]
            finished += [i for i in range(3) if done[i] and i not in finished]
            if term or trunc:
                break
        outcome = "success" if info.get("is_success") else (info.get("failure") or "time-out")
        back_to = None
        if outcome == "repeated_goal":  # the finished region the T is back in
            back_to = "the region just finished" if int(np.argmin(d)) == finished[-1] \
                else "an earlier region"
        rows.append({"seed": s, "outcome": outcome, "closest": closest, "back_to": back_to})
    env.close()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demos", required=True)
    ap.add_argument("--model", default=None, help="a saved policy folder (optional)")
    ap.add_argument("--episodes", type=int, default=50, help="policy episodes")
    ap.add_argument("--demo-episodes", type=int, default=100)
    ap.add_argument("--obs-mode", default="keypoints")
    ap.add_argument("--seed", type=int, default=0, help="evaluation seed, as camp-cli eval --seed")
    ap.add_argument("--max-steps", type=int, default=None,
                    help="episode limit instead of the task's (as camp-cli eval --max-steps)")
    ap.add_argument("--near", type=float, default=20.0,
                    help="a miss by at most this many px beyond the 30 px line is a near miss")
    args = ap.parse_args()

    d = demo_depths(args.demos, args.demo_episodes)
    print(f"demonstrations ({args.demo_episodes}): closest approach to a region left behind: "
          f"median {np.median(d):.1f} px, 90th percentile {np.percentile(d, 90):.1f}, "
          f"max {d.max():.1f}; {100 * np.mean(d > DONE_RADIUS - 10):.0f}% within 10 px of the line")
    if args.model is None:
        return
    rows = policy_depths(args.model, args.episodes, args.obs_mode, args.seed, args.max_steps)
    closest = np.stack([r["closest"] for r in rows])
    near = (closest > DONE_RADIUS) & (closest <= DONE_RADIUS + args.near)
    reached = closest <= DONE_RADIUS
    print(f"policy ({args.episodes} episodes): {int(reached.sum())} of {closest.size} region "
          f"visits counted; {int(near.sum())} near misses (30 to {30 + args.near:.0f} px); median "
          f"depth of the counted ones {np.median(closest[reached]):.1f} px")
    by_outcome = Counter(r["outcome"] for r in rows)
    after_near = Counter(r["outcome"] for r, n in zip(rows, near.any(axis=1)) if n)
    for outcome, n in sorted(by_outcome.items()):
        print(f"  {outcome:>14}: {n:2d} episodes, {after_near.get(outcome, 0):2d} of them with a "
              f"near miss")
    back = Counter(r["back_to"] for r in rows if r["back_to"])
    if back:
        print("  repeated goals went back to: " + ", ".join(f"{k} {v}" for k, v in back.items()))


if __name__ == "__main__":
    main()
