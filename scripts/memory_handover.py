"""Does the policy pick the right third region when its memory holds the expert's history?

Multi-Goals, on fresh expert demonstrations (seeds disjoint from training and evaluation): the
policy is fed the demonstration step by step (its memory and observation history see the
demonstration's observations and executed actions, as in training) up to the moment the second
region counts as done (``--at done``: the T just inside it, where the observation does not say
which way to go next), or the T has left it (``--at left``: the expert's third leg has begun and
the observation gives the direction away). From there the policy drives, closed loop, from the
demonstration's exact state. The only right move is to the third region; going back to either
finished one is a ``repeated_goal``.

If CAMP picks the third region far more often than DP here, its memory works on histories like
the demonstrations, and what fails in full rollouts is the memory on the policy's own histories.
If not, the head does not use what the memory holds.

    python scripts/memory_handover.py --model RUN/models/MemoryT_MultiGoals-v0__camp__320__s0 \
        --model RUN/models/MemoryT_MultiGoals-v0__dp__320__s0 --episodes 40
"""

from __future__ import annotations

import argparse
import tempfile
from collections import Counter
from pathlib import Path

from camp import envs
from camp.data import load_dataset
from camp.evaluation.demos import collect_demonstrations
from camp.base import load

TASK = "MemoryT/MultiGoals-v0"
FRESH_SEED = 200_000  # fresh demonstrations: far from training (0 up) and evaluation (10^6 up)


def handover_step(env, ep, at: str) -> int | None:
    """The step after which the second region is done (``at="done"``) or left (``"left"``)."""
    env.reset(seed=ep.seed)
    for t, a in enumerate(ep.actions):
        env.step(a)
        p = env.unwrapped.privileged_info()
        if int(p["done"].sum()) == 2 and (at == "done" or int(p["left"].sum()) == 2):
            return t + 1
    return None


def teacher_forced_state(est, ep, upto: int, seed: int) -> dict:
    """The policy's state after the demonstration's first ``upto`` steps: its memory remembers
    what the expert did, not what the policy would have done."""
    state = est.initial_state(1)
    state["noise_key"][:] = seed  # as RolloutPolicy.reset(seed) keys it
    for t in range(upto):
        obs = {k: v[t] for k, v in ep.obs.items()}
        state = est.observe(obs["state"] if list(obs) == ["state"] else obs, ep.actions[t], state)
    return state


def run(model: str, demos, obs_mode: str, budget: int, at: str) -> Counter:
    est = load(model, device="cpu")
    env = envs.make_env(TASK, obs_mode=obs_mode, max_episode_steps=10_000)
    outcomes: Counter = Counter()
    for ep in demos:
        upto = handover_step(env, ep, at)
        if upto is None:
            continue
        state = teacher_forced_state(est, ep, upto, seed=ep.seed)
        env.reset(seed=ep.seed)
        for a in ep.actions[:upto]:
            obs, _, _, _, info = env.step(a)
        outcome = "time-out"
        for _ in range(budget):
            action, state = est.predict(obs, state)
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                outcome = "third region" if info.get("is_success") else info.get("failure")
                break
        outcomes[outcome] += 1
    env.close()
    return outcomes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", action="append", required=True, help="repeatable")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--obs-mode", default="keypoints")
    ap.add_argument("--budget", type=int, default=200, help="policy steps after the handover")
    ap.add_argument("--at", choices=("done", "left"), default="done")
    ap.add_argument("--action-noise", type=float, default=0.0,
                    help="collect the fresh demos with this noise (as the model's own demos)")
    ap.add_argument("--settle-radius", type=float, default=None,
                    help="the expert's settle radius for the fresh demos (30: the earlier expert, "
                         "which left a region on the 30 px line), to match a model's demos")
    args = ap.parse_args()
    if args.settle_radius is not None:
        from pusht_tasks.experts.tasks import MultiGoalsExpert

        MultiGoalsExpert.settle_radius = args.settle_radius
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fresh.h5"
        collect_demonstrations(TASK, args.episodes, FRESH_SEED, path, obs_mode=args.obs_mode,
                               progress=False, action_noise=args.action_noise)
        demos = list(load_dataset(path))
    for model in args.model:
        out = run(model, demos, args.obs_mode, args.budget, args.at)
        n = sum(out.values())
        cells = ", ".join(f"{k} {v}" for k, v in out.most_common())
        print(f"{Path(model).name}: {n} handovers: {cells}; third region "
              f"{100 * out['third region'] / max(n, 1):.0f}%")


if __name__ == "__main__":
    main()
