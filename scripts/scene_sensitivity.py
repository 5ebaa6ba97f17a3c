"""Does a policy's plan follow the scene, or its own hand? The copycat check.

Along demonstrations it did not train on, teacher-forced up to step ``t`` (the expert's
observations and actions go into the policy's history and memory, ``est.observe``), the policy
plans a chunk from the observation at ``t`` (``est.predict``), once as recorded and once with
chosen observation columns shifted by ``delta``. Reported per step: how far the chunk's last
target moves per unit of shift, ``d target / d scene``. A policy that reads the object it is
going for moves its target with it (about 1 on the way to a grasp); one that extrapolates its
own hand's path does not (about 0), and in closed loop it lands where its first move pointed.

Block-Swap (the two cubes' x are columns 0 and 7 of ``state``, the TCP target's x is action 0)::

    python scripts/scene_sensitivity.py --policy runs/<model> --demos heldout.h5 \\
        --part state --columns 0,7 --action-dim 0 --steps 0,8,12,16

Held-out demonstrations: ``camp-cli collect --task ... --episodes 20 --seed 900000``.
"""

from __future__ import annotations

import copy
from typing import Any, Sequence

import click
import numpy as np


def chunk_end(est: Any, obs: dict, state: Any, first: bool) -> np.ndarray:
    """The last target of the chunk ``est`` plans from ``obs`` (``state`` is not changed)."""
    action, after = est.predict(obs, copy.deepcopy(state), episode_start=np.array([first]))
    queue = after.get("queue")
    if queue is None:  # a policy without a plan queue: its action is the plan
        return np.asarray(action)
    left = int(np.asarray(after["queue_len"]).reshape(-1)[0])
    return np.asarray(queue[0][left - 1]) if left > 0 else np.asarray(action)


def scene_sensitivity(est: Any, episodes: Sequence[Any], part: str, columns: Sequence[int],
                      action_dim: int, steps: Sequence[int], delta: float = 0.02
                      ) -> dict[int, tuple[float, float, int]]:
    """``{t: (mean, std, n)}`` of ``d target[action_dim] / d obs[part][columns]`` over the
    episodes long enough to reach step ``t``."""
    out = {}
    for t in steps:
        values = []
        for ep in episodes:
            if len(ep.actions) <= t:
                continue
            obs = {k: np.asarray(v[t], np.float32) for k, v in ep.obs.items()}
            state = None
            for k in range(t):
                state = est.observe({key: np.asarray(v[k], np.float32) for key, v in ep.obs.items()},
                                    np.asarray(ep.actions[k], np.float32), state,
                                    episode_start=np.array([k == 0]))
            base = chunk_end(est, obs, state, t == 0)
            moved = dict(obs)
            moved[part] = obs[part].copy()
            moved[part][list(columns)] += delta
            shifted = chunk_end(est, moved, state, t == 0)
            values.append(float(shifted[action_dim] - base[action_dim]) / delta)
        if values:
            out[int(t)] = (float(np.mean(values)), float(np.std(values)), len(values))
    return out


@click.command()
@click.option("--policy", required=True, help="A saved policy's folder.")
@click.option("--demos", required=True, help="Demonstrations it did not train on (.h5).")
@click.option("--part", default="state", show_default=True, help="The observation part to shift.")
@click.option("--columns", required=True, help="Its columns to shift together, e.g. 0,7.")
@click.option("--action-dim", type=int, required=True, help="The target dimension to read.")
@click.option("--steps", default="0,8,12,16", show_default=True, help="Steps to plan from.")
@click.option("--delta", type=float, default=0.02, show_default=True, help="The shift (obs units).")
@click.option("--episodes", type=int, default=20, show_default=True)
def main(policy, demos, part, columns, action_dim, steps, delta, episodes):
    from camp.base import load
    from camp.data import load_dataset

    est = load(policy)
    ds = load_dataset(demos)
    eps = ds.episodes[:episodes]
    if part not in eps[0].obs:
        raise click.BadParameter(f"the demonstrations have no part {part!r}; they have "
                                 f"{sorted(eps[0].obs)}", param_hint="--part")
    cols = [int(c) for c in columns.split(",")]
    res = scene_sensitivity(est, eps, part, cols, action_dim, [int(s) for s in steps.split(",")],
                            delta)
    click.echo(f"d target[{action_dim}] / d {part}{cols} ({len(eps)} episodes, shift {delta}):")
    for t, (mean, std, n) in res.items():
        click.echo(f"  step {t:>3}: {mean:+.2f} +- {std:.2f}  ({n} episodes)")


if __name__ == "__main__":
    main()
