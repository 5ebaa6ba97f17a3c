"""How consistent are the demonstrations? Actions at near-identical states of different episodes.

For ``--samples`` random steps, finds the nearest step (Euclidean, raw observation units) of any
*other* episode and compares the two actions. Over the closest quarter of those pairs it prints
the median observation distance, the median action difference and the fraction of pairs whose
actions differ by more than 40 px. A demonstrator whose action is a function of what it sees gives
small differences; one that picks pushes at random gives large ones, which a memoryless policy
cannot learn and a memory policy has to average over.

    python scripts/demo_consistency.py RUN/demos/MemoryT_MultiGoals-v0__keypoints__200.h5
"""

from __future__ import annotations

import argparse

import numpy as np

from camp.data import load_dataset


def consistency(path: str, samples: int = 1500, seed: int = 0) -> tuple[float, float, float]:
    """``(median obs distance, median action difference, fraction > 40)`` over the closest
    quarter of cross-episode nearest-neighbour pairs."""
    obs, acts, ep_ids = [], [], []
    for i, ep in enumerate(load_dataset(path)):
        n = len(ep.actions)
        obs.append(np.concatenate([np.asarray(v)[:n].reshape(n, -1) for v in ep.obs.values()], 1))
        acts.append(ep.actions)
        ep_ids.append(np.full(n, i))
    O, A, E = np.concatenate(obs), np.concatenate(acts), np.concatenate(ep_ids)
    idx = np.random.default_rng(seed).choice(len(O), min(samples, len(O)), replace=False)
    dist, diff = [], []
    for i in idx:
        d = np.linalg.norm(O - O[i], axis=1)
        d[E == E[i]] = np.inf
        j = int(np.argmin(d))
        dist.append(d[j])
        diff.append(np.linalg.norm(A[j] - A[i]))
    dist, diff = np.array(dist), np.array(diff)
    close = dist < np.percentile(dist, 25)
    return float(np.median(dist[close])), float(np.median(diff[close])), float((diff[close] > 40).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("demos", nargs="+")
    ap.add_argument("--samples", type=int, default=1500)
    args = ap.parse_args()
    for path in args.demos:
        d, a, f = consistency(path, args.samples)
        print(f"{path}: obs distance {d:.1f}, action difference {a:.1f}, > 40 px {100 * f:.0f}%")


if __name__ == "__main__":
    main()
