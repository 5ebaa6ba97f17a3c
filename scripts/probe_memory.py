"""Does a trained CAMP memory know the hidden variable? A linear probe on its codes.

Runs the trained memory over every demonstration (teacher-forced on the demo's own observations
and actions, exactly as in training), then fits least-squares linear probes from (a) the memory
code ``m_t`` (after VQ), (b) the LSTM state ``h_t`` (before VQ) and (c) the current observation
alone to the task's hidden progress flags stored in ``env_states`` (e.g. Multi-Goals' "done"
flags). Half of the episodes fit the probe, the other half score it (accuracy of the rounded
prediction, per flag). If (a) is no better than (c), the head cannot use what the code lacks.

    python scripts/probe_memory.py --model RUN/models/TASK__camp__200__s0 \
        --demos RUN/demos/TASK__keypoints__200.h5 --hidden 10:13
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from camp.estimator import load as load_estimator
from camp.data import load_dataset
from camp.training import build_flat_data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--demos", required=True)
    ap.add_argument("--hidden", required=True,
                    help="START:STOP slice of env_states holding the hidden flags (0/1)")
    args = ap.parse_args()
    lo, hi = (int(v) for v in args.hidden.split(":"))
    est = load_estimator(args.model, device="cpu")
    net, cfg, spec = est.model_, est.config_, est.spec_
    episodes = load_dataset(args.demos, load_env_states=True)
    data = build_flat_data(episodes, spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                           est.normalizer_, cfg["horizon"], cfg["n_obs_steps"], net,
                           torch.device("cpu"))
    feats = {"code m_t": [], "lstm h_t": [], "observation": []}
    labels, which = [], []
    with torch.no_grad():
        for i, ep in enumerate(episodes):
            s, n = int(data.starts[i]), int(data.lengths[i])
            pos = torch.arange(s, s + n)
            enc = net.encode(data.lowdim[pos], {})
            x = net.memory_input(enc, data.actions[pos])[None]
            h = net.memory(x)[0]
            m, _, _ = net.memory_code(h)
            feats["code m_t"].append(m.numpy())
            feats["lstm h_t"].append(h.numpy())
            feats["observation"].append(data.lowdim[pos].numpy())
            env_states = ep.env_states if not isinstance(ep.env_states, dict) else \
                np.concatenate([np.asarray(v).reshape(len(v), -1) for v in ep.env_states.values()], 1)
            labels.append(np.asarray(env_states)[:n, lo:hi])
            which.append(np.full(n, i))
    y = np.concatenate(labels)
    ep_id = np.concatenate(which)
    train = ep_id % 2 == 0
    print(f"{len(y)} steps, {len(episodes)} episodes; flags' base rate {y.mean(0).round(2)}")
    for name, parts in feats.items():
        X = np.concatenate(parts)
        X = np.concatenate([X, np.ones((len(X), 1))], 1)
        w, *_ = np.linalg.lstsq(X[train], y[train], rcond=None)
        acc = ((X[~train] @ w > 0.5) == (y[~train] > 0.5)).mean(0)
        print(f"{name:>12}: held-out accuracy per flag {acc.round(3)}  mean {acc.mean():.3f}")


if __name__ == "__main__":
    main()
