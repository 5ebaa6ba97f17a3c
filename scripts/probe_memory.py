"""Does a trained CAMP memory know the hidden variable? A linear probe on its codes.

Runs the trained memory over every demonstration (teacher-forced on the demo's own observations
and actions, exactly as in training), then fits least-squares linear probes from (a) the memory
code ``m_t`` (after VQ), (b) the LSTM state ``h_t`` (before VQ), (c) the current observation
alone and (a) with (c), what the head sees, to the task's hidden progress flags stored in
``env_states`` (e.g. Multi-Goals' "done" flags). Half of the episodes fit the probe, the other
half score it (accuracy of the rounded prediction, per flag). If (a) is no better than (c), the
head cannot use what the code lacks. For a VQ memory, (d) the code index alone is scored by a
lookup table: each codebook entry predicts the majority flags of the training steps it
quantized, which is the most any head can read from the discrete code, linear or not.

    python scripts/probe_memory.py --model RUN/models/TASK__camp__200__s0 \
        --demos RUN/demos/TASK__keypoints__200.h5 --hidden 10:13

``--rollouts N`` also scores the ``h_t`` probe on the policy's own closed-loop episodes
(evaluation seeds, the flags read from the env's ``get_state()``): a memory that knows the
flags on the demonstrations but not on its own rollouts has been driven off its training
distribution by the policy's trajectories.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from camp.base import load as load_estimator
from camp.data import load_dataset
from camp.data.flat import build_flat_data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--demos", required=True)
    ap.add_argument("--hidden", required=True,
                    help="START:STOP slice of env_states holding the hidden flags (0/1)")
    ap.add_argument("--obs-mode", default="keypoints", help="the model's observation mode")
    ap.add_argument("--rollouts", type=int, default=0,
                    help="also score the h_t probe on this many closed-loop episodes")
    args = ap.parse_args()
    lo, hi = (int(v) for v in args.hidden.split(":"))
    est = load_estimator(args.model, device="cpu")
    net, cfg, spec = est.model_, est.config_, est.spec_
    episodes = load_dataset(args.demos, load_env_states=True)
    data = build_flat_data(episodes, spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                           est.normalizer_, cfg["horizon"], cfg["n_obs_steps"], net,
                           torch.device("cpu"))
    feats = {"code m_t": [], "lstm h_t": [], "observation": []}
    labels, which, codes = [], [], []
    with torch.no_grad():
        for i, ep in enumerate(episodes):
            s, n = int(data.starts[i]), int(data.lengths[i])
            pos = torch.arange(s, s + n)
            enc = net.encode(data.lowdim[pos], {})
            x = net.memory_input(enc, data.actions[pos])[None]
            h = net.memory(x)[0]
            m, _, idx = net.memory_code(h)
            feats["code m_t"].append(m.numpy())
            if idx is not None:
                codes.append(idx.reshape(-1).numpy())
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
    feats["code m_t + obs."] = [np.concatenate([m, o], 1)
                                for m, o in zip(feats["code m_t"], feats["observation"])]
    truth = y[~train] > 0.5
    decision = decision_windows(y, ep_id)[~train]
    print(f"held-out: {len(truth)} steps, {int(decision.sum())} of them in decision windows (the "
          f"{DECISION_STEPS} steps after a flag turns on, when the next goal is chosen)")
    for name, parts in feats.items():
        X = np.concatenate(parts)
        X = np.concatenate([X, np.ones((len(X), 1))], 1)
        w, *_ = np.linalg.lstsq(X[train], y[train], rcond=None)
        report(name, X[~train] @ w > 0.5, truth, decision)
        if name == "lstm h_t":
            w_h = w
    if codes:  # the best any head can read from the discrete code alone, linear or not
        report("code index", code_lookup(np.concatenate(codes), y, train), truth, decision,
               "(majority flags of each codebook entry)")
    if args.rollouts:
        Xr, yr, tr = rollout_hidden(est, spec["env_id"], args.rollouts, lo, hi, args.obs_mode)
        hit = (Xr @ w_h > 0.5) == (yr > 0.5)
        acc = hit.mean(0)
        print(f"{'h_t, rollouts':>12}: accuracy per flag {acc.round(3)}  mean {acc.mean():.3f} "
              f"({len(yr)} steps; flags' base rate {yr.mean(0).round(2)}; always guessing the "
              f"commoner value scores {np.maximum(yr.mean(0), 1 - yr.mean(0)).round(2)})")
        # closed-loop episodes run longer than any demonstration: is the memory lost in time?
        longest = int(data.lengths.max())
        for name, sel in [(f"t < {longest} (the longest demo)", tr < longest),
                          (f"t >= {longest}", tr >= longest)]:
            if sel.any():
                print(f"{'':>12}  {name}: mean accuracy {hit[sel].mean():.3f} over {int(sel.sum())} "
                      f"steps")


DECISION_STEPS = 40


def decision_windows(y: np.ndarray, ep_id: np.ndarray) -> np.ndarray:
    """Steps within ``DECISION_STEPS`` after any flag of their episode turns on."""
    out = np.zeros(len(y), bool)
    for i in np.unique(ep_id):
        rows = np.flatnonzero(ep_id == i)
        for t in np.flatnonzero((np.diff(y[rows], axis=0) > 0.5).any(1)) + 1:
            out[rows[t:t + DECISION_STEPS]] = True
    return out


def report(name: str, pred: np.ndarray, truth: np.ndarray, decision: np.ndarray,
           note: str = "") -> None:
    hit = pred == truth
    print(f"{name:>15}: held-out accuracy per flag {hit.mean(0).round(3)}  mean "
          f"{hit.mean():.3f}; all flags right {hit.all(1).mean():.3f}, in decision windows "
          f"{hit[decision].all(1).mean():.3f} {note}".rstrip())


def code_lookup(codes: np.ndarray, y: np.ndarray, train: np.ndarray) -> np.ndarray:
    """Held-out flag predictions: each step gets the majority flags of its VQ code on the
    training half (the base rate for a code never seen there)."""
    base = y[train].mean(0) > 0.5
    table = {int(c): y[train & (codes == c)].mean(0) > 0.5 for c in np.unique(codes[train])}
    return np.array([table.get(int(c), base) for c in codes[~train]]).reshape(-1, y.shape[1])


def rollout_hidden(est, env_id: str, episodes: int, lo: int, hi: int, obs_mode: str
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``[h_t, 1]`` rows, the true flags and the time step, at every step of closed-loop
    episodes."""
    from camp import envs
    from camp.evaluation import EVAL_SEED_OFFSET

    env = envs.make_env(env_id, obs_mode=obs_mode)
    policy = est.as_policy()
    feats, flags, steps = [], [], []
    for k in range(episodes):
        seed = EVAL_SEED_OFFSET + k
        obs, _ = env.reset(seed=seed)
        policy.reset(seed=seed)
        t = 0
        while True:
            steps.append(t)
            t += 1
            flags.append(np.asarray(env.unwrapped.get_state()).reshape(-1)[lo:hi])
            action = policy.act(obs)
            feats.append(policy.state["h"][0, -1].copy())  # top layer: what this step's code saw
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
    X = np.array(feats)
    return np.concatenate([X, np.ones((len(X), 1))], 1), np.array(flags), np.array(steps)


if __name__ == "__main__":
    main()
