"""Regenerate the Push-T reference fixture from gym-pusht (run it in a separate venv).

gym-pusht needs pymunk < 7 and pygame/OpenCV, none of which the project installs, so this script
runs in its own environment::

    python3 -m venv /work/ref_venv && /work/ref_venv/bin/pip install gym-pusht
    /work/ref_venv/bin/python scripts/make_pusht_reference.py tests/fixtures/pusht_reference.npz

It records, for each case, the initial state and a contact-rich action sequence (pusher targets
drawn around the block's centre, so that the pusher keeps hitting the block) with the reference's
state observation and coverage after every step. Half of the cases start from ``reset(seed=s)``
(checking that a seed gives the reference's initial state), half from
``reset(options={"reset_to_state": ...})``. ``tests/test_pusht_reference.py`` replays them on
:mod:`pusht_tasks`.
"""

from __future__ import annotations

import argparse
import json
import math

import gymnasium as gym
import numpy as np


def contact_rich_actions(obs: np.ndarray, rng: np.random.Generator, env, n_steps: int):
    """Step ``env`` with targets around the block's centre of gravity; return actions, obs, cov."""
    actions, states, covs = [], [obs.copy()], []
    for _ in range(n_steps):
        bx, by, ang = obs[2], obs[3], obs[4]
        # centre of gravity of the T (body-frame (0, 45))
        cx, cy = bx - 45.0 * math.sin(ang), by + 45.0 * math.cos(ang)
        a = np.array([cx, cy]) + rng.normal(0.0, 35.0, size=2)
        a = np.clip(a, 0.0, 512.0)
        obs, _, _, _, info = env.step(a)
        actions.append(a)
        states.append(obs.copy())
        covs.append(info["coverage"])
    return np.array(actions), np.array(states), np.array(covs)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", help="output .npz path")
    p.add_argument("--cases", type=int, default=40)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--seed", type=int, default=2024)
    args = p.parse_args()

    import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
    import pymunk

    env = gym.make("gym_pusht/PushT-v0", obs_type="state").unwrapped
    rng = np.random.default_rng(args.seed)
    seeds, resets, acts, states, covs = [], [], [], [], []
    for case in range(args.cases):
        seed = 1000 + case
        if case % 2 == 0:
            reset_state = np.full(5, np.nan)
            obs, _ = env.reset(seed=seed)
        else:
            reset_state = np.array([rng.uniform(60, 450), rng.uniform(60, 450),
                                    rng.uniform(120, 390), rng.uniform(120, 390),
                                    rng.uniform(-np.pi, np.pi)])
            obs, _ = env.reset(seed=seed, options={"reset_to_state": reset_state})
        a, s, c = contact_rich_actions(obs, rng, env, args.steps)
        seeds.append(seed)
        resets.append(reset_state)
        acts.append(a)
        states.append(s)
        covs.append(c)
    meta = {"source": "gym-pusht PushT-v0 (obs_type=state)", "pymunk": pymunk.version,
            "numpy": np.__version__, "cases": args.cases, "steps": args.steps,
            "generator_seed": args.seed}
    np.savez_compressed(args.out, seeds=np.array(seeds), reset_states=np.array(resets),
                        actions=np.array(acts), states=np.array(states),
                        coverage=np.array(covs), meta=np.array(json.dumps(meta)))
    print(f"wrote {args.out}: {meta}")


if __name__ == "__main__":
    main()
