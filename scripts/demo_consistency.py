"""How consistent are the demonstrations? What the expert does next at near-identical states.

For ``--samples`` random steps, finds the nearest step (Euclidean, raw observation units) of any
*other* episode and compares what the two episodes do from there: the next ``--horizon``-step
action chunk (mean per-step distance; the policy predicts chunks of 8). Over the closest quarter
of those pairs it prints the median observation distance, the median chunk difference and the
fraction of chunk pairs more than 40 px apart (the measure of ``benchmarks/expert_quality.py``). A demonstrator whose
actions are a function of what it sees gives small differences; one that decides on things a
viewer cannot see (a random push, a drawn push length) gives large ones, which a memoryless
policy cannot learn and a memory policy has to average over.

    python scripts/demo_consistency.py RUN/demos/MemoryT_MultiGoals-v0__keypoints__320.h5 --episodes 200
"""

from __future__ import annotations

import argparse

import numpy as np

from camp.data import load_dataset
from camp.evaluation.expert_quality import chunk_disagreement


def consistency(path: str, samples: int = 1500, seed: int = 0, horizon: int = 8,
                episodes: int | None = None) -> dict[str, float]:
    """:func:`camp.evaluation.expert_quality.chunk_disagreement` of a demonstration file (the
    expert's own actions, where the demos were collected with execution noise)."""
    obs, actions = [], []
    for ep in load_dataset(path, episodes=episodes):
        n = len(ep.actions)
        obs.append(np.concatenate([np.asarray(v)[:n].reshape(n, -1) for v in ep.obs.values()], 1))
        actions.append(np.asarray(ep.label_actions))
    r = chunk_disagreement(obs, actions, samples=samples, seed=seed, horizon=horizon)
    return {"obs_distance": r["obs_distance"], "chunk_difference": r["chunk_disagreement"],
            "chunks_over_40px": r["chunks_over_40px"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("demos", nargs="+")
    ap.add_argument("--samples", type=int, default=1500)
    ap.add_argument("--horizon", type=int, default=8)
    ap.add_argument("--episodes", type=int, default=None,
                    help="use the first N episodes (compare files at the same size)")
    args = ap.parse_args()
    for path in args.demos:
        r = consistency(path, args.samples, horizon=args.horizon, episodes=args.episodes)
        print(f"{path}: obs distance {r['obs_distance']:.1f}, {args.horizon}-step chunk difference "
              f"{r['chunk_difference']:.1f}, chunks > 40 px {100 * r['chunks_over_40px']:.0f}%")


if __name__ == "__main__":
    main()
