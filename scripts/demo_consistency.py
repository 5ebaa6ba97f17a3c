"""How consistent are the demonstrations? What the expert does next at near-identical states.

For ``--samples`` random steps, finds the nearest step (Euclidean, raw observation units) of any
*other* episode and compares what the two episodes do from there: the next action and the next
``--horizon``-step action chunk (mean per-step distance; the policy predicts chunks of 8). Over the
closest quarter of those pairs it prints the median observation distance, the median action and
chunk differences and the fraction of chunk pairs more than 40 px apart. A demonstrator whose
actions are a function of what it sees gives small differences; one that decides on things a
viewer cannot see (a random push, a drawn push length) gives large ones, which a memoryless
policy cannot learn and a memory policy has to average over.

    python scripts/demo_consistency.py RUN/demos/MemoryT_MultiGoals-v0__keypoints__320.h5 --episodes 200
"""

from __future__ import annotations

import argparse

import numpy as np

from camp.data import load_dataset


def consistency(path: str, samples: int = 1500, seed: int = 0, horizon: int = 8,
                episodes: int | None = None) -> dict[str, float]:
    """Medians over the closest quarter of cross-episode nearest-neighbour pairs (see above)."""
    obs, chunks, ep_ids = [], [], []
    for i, ep in enumerate(load_dataset(path, episodes=episodes)):
        n = len(ep.actions)
        obs.append(np.concatenate([np.asarray(v)[:n].reshape(n, -1) for v in ep.obs.values()], 1))
        idx = np.minimum(np.arange(n)[:, None] + np.arange(horizon)[None], n - 1)
        chunks.append(ep.actions[idx])
        ep_ids.append(np.full(n, i))
    O, C, E = np.concatenate(obs), np.concatenate(chunks), np.concatenate(ep_ids)
    idx = np.random.default_rng(seed).choice(len(O), min(samples, len(O)), replace=False)
    dist, first, chunk = [], [], []
    for i in idx:
        d = np.linalg.norm(O - O[i], axis=1)
        d[E == E[i]] = np.inf
        j = int(np.argmin(d))
        dist.append(d[j])
        first.append(np.linalg.norm(C[j, 0] - C[i, 0]))
        chunk.append(np.linalg.norm(C[j] - C[i], axis=1).mean())
    dist, first, chunk = np.array(dist), np.array(first), np.array(chunk)
    close = dist < np.percentile(dist, 25)
    return {"obs_distance": float(np.median(dist[close])),
            "action_difference": float(np.median(first[close])),
            "chunk_difference": float(np.median(chunk[close])),
            "chunks_over_40px": float((chunk[close] > 40).mean())}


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
        print(f"{path}: obs distance {r['obs_distance']:.1f}, action difference "
              f"{r['action_difference']:.1f}, {args.horizon}-step chunk difference "
              f"{r['chunk_difference']:.1f}, chunks > 40 px {100 * r['chunks_over_40px']:.0f}%")


if __name__ == "__main__":
    main()
