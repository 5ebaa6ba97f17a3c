"""Speed of the policies on CPU: CAMP's inference in detail, every method's training step and
predict per env step, and LeRobot's Diffusion Policy and ACT at the same sizes.

Prints, for ``state`` policies of the chosen preset (Push-T-sized: 5-D state, 2-D action,
300-step episodes, synthetic smooth demonstrations - the speed does not depend on what the data
mean):

* CAMP's per-step memory update (encode + one LSTM step + VQ + code MLP), one action chunk
  (16 DDIM steps of the head, batch 1; traced U-Net as ``predict`` uses it on CPU, and eager
  for comparison), the amortized cost per env step of ``predict`` and its share of a 10 Hz
  control period, and that it does not grow with the episode (steps 10 and 1000), unlike a
  policy that re-encodes its growing history every step (the same LSTM over the whole history);
* for every method (``--methods``; default camp, dp, dp-history, ptp, act): parameters, one
  training step (ms and samples/s; CAMP's by stage: memory pretraining, frozen warm-up,
  finetuning) and ``predict`` per env step over an episode (chunks sampled when the queue
  empties, as in a rollout);
* with ``--lerobot-python PY`` (a venv with lerobot 0.4.4, which needs torch < 2.11):
  LeRobot's DiffusionPolicy and ACTPolicy at this project's DP and ACT sizes
  (``benchmarks/lerobot_speed.py`` in that interpreter), ours again in that interpreter (same
  torch as LeRobot), and the ratios, all in one run.

Run: ``OMP_NUM_THREADS=1 python benchmarks/policy_speed.py --threads 1`` (numbers are noisy on
a machine that others share; say so when you report them).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from camp import CAMP
from camp.data import Dataset, Episode
from camp.policies import make_policy, method_params
from camp.training import MetricLogger
from timing import mean_time

METHODS = ("camp", "dp", "dp-history", "ptp", "act")
TINY_CAMP = {"pretrain_steps": 1, "warmup_steps": 1, "finetune_steps": 1}
#: one training step at each of these budgets fits (no learning: only the shapes matter)
TINY = {"pretrain_steps": 1, "warmup_steps": 1, "finetune_steps": 1, "steps": 1}


def synthetic_pusht_like(n_episodes: int, length: int, seed: int = 0) -> Dataset:
    """Smooth random trajectories with Push-T's shapes (state 5-D, action 2-D in [0, 512])."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n_episodes):
        t = np.linspace(0, 1, length + 1)[:, None]
        freq = rng.uniform(0.5, 2.0, (1, 5))
        phase = rng.uniform(0, 2 * np.pi, (1, 5))
        state = (256 + 200 * np.sin(2 * np.pi * freq * t + phase)).astype(np.float32)
        actions = state[1:, :2] + rng.normal(0, 2.0, (length, 2)).astype(np.float32)
        eps.append(Episode(obs={"state": state}, actions=actions))
    return Dataset(eps, env_id="Synthetic/PushTShaped-v0")


def inference(est: CAMP, length: int, repeat: int) -> dict[str, float]:
    net = est.model_
    obs = np.full(5, 256.0, np.float32)
    low = torch.as_tensor(est.normalizer_.normalize("state", obs[None]))
    out: dict[str, float] = {}
    with torch.inference_mode():
        state = net.memory.initial_state(1)
        a = torch.zeros(1, 2)

        def memory_step():
            enc = net.encode(low, {})
            x = net.memory_input(enc, a)
            h, _ = net.memory.step(x, state)
            net.memory_code(h)

        out["memory_step_ms"] = 1e3 * mean_time(memory_step, repeat * 10)
        feats = net.obs_features(net.encode(low, {}))
        h, _ = net.memory.step(net.memory_input(net.encode(low, {}), a), state)
        code, _, _ = net.memory_code(h)
        cond = net.condition(feats[:, None], code)
        noise = torch.randn(1, est.config_["horizon"], 2)
        out["chunk_eager_ms"] = 1e3 * mean_time(lambda: net.head.sample(cond, noise), repeat)
        fast = est._head_forward()  # what predict uses on CPU (traced U-Net)
        out["chunk_ms"] = 1e3 * mean_time(lambda: net.head.sample(cond, noise, fast), repeat)

    # amortized predict (the real inference path, numpy in and out), at steps ~10 and ~1000
    def per_step_at(t_start: int, n: int) -> float:
        st = None
        for _ in range(t_start):  # advance to t_start (not timed)
            _, st = est.predict(obs, st)
        t0 = time.perf_counter()
        for _ in range(n):
            _, st = est.predict(obs, st)
        return (time.perf_counter() - t0) / n

    k = est.config_["n_action_steps"]
    n = max(k * 5, 40)
    out["predict_ms_per_step_at_10"] = 1e3 * per_step_at(10, n)
    out["predict_ms_per_step_at_1000"] = 1e3 * per_step_at(1000, n)

    # contrast: re-running the same memory over the whole observation history every step
    def history_cost(t: int) -> float:
        x = torch.zeros(1, t, net.memory.start_token.shape[0])
        with torch.inference_mode():
            return 1e3 * mean_time(lambda: net.memory(x), max(repeat // 2, 3), warmup=1)

    out["rerun_history_ms_at_10"] = history_cost(10)
    out["rerun_history_ms_at_1000"] = history_cost(1000)
    return out


def train_speed(method: str, preset: str, data: Dataset, steps: int,
                **overrides) -> dict[str, float]:
    """Milliseconds per training step and samples per second, by stage, timed over ``steps``
    steps after a short warm-up run; the trainer is the one ``fit`` uses."""
    est = make_policy(method, preset=preset, seed=0, verbose=False, device="cpu", **overrides)
    cfg, spec, norm, net, flat = est._prepare(data)
    tr = est._trainer(net, flat, cfg, 0, MetricLogger(None, []), False)
    out: dict[str, float] = {}

    def timed(name: str, run, samples: float) -> None:
        run(2)
        t0 = time.perf_counter()
        run(steps)
        dt = (time.perf_counter() - t0) / steps
        out[f"{name}_ms"] = 1e3 * dt
        out[f"{name}_samples_per_s"] = samples / dt

    b = cfg["batch_size"]
    if method == "act":
        timed("train", lambda n: tr.train(n, 0), b)
    elif getattr(net, "memory", None) is not None:
        mean_len = float(np.mean(flat.lengths))
        # (episode, t) reconstructions per memory step
        timed("pretrain", tr.pretrain, cfg["memory_batch_size"] * mean_len)
        timed("warmup", lambda n: tr.train_head(n, n, cfg["alpha"], "warmup"), b)
        timed("train", lambda n: tr.train_head(n, 0, cfg["alpha"], "finetune"), b)
    else:
        timed("train", lambda n: tr.train_head(n, 0, 1.0, method), b)
    out["params"] = float(sum(p.numel() for p in net.parameters()))
    return out


def predict_speed(est, data: Dataset, steps: int, repeat: int = 3) -> float:
    """Milliseconds of ``predict`` per env step over the first ``steps`` steps of an episode
    (numpy in and out; chunks planned whenever the queue empties), best of ``repeat``."""
    obs = data[0].obs["state"][:steps]
    best = float("inf")
    for _ in range(repeat):
        state = None
        t0 = time.perf_counter()
        for o in obs:
            _, state = est.predict(o, state)
        best = min(best, (time.perf_counter() - t0) / len(obs))
    return 1e3 * best


def method_rows(methods: list[str], preset: str, data: Dataset, train_steps: int,
                predict_steps: int, **overrides) -> dict[str, dict[str, float]]:
    """Training and predict speed of each method at ``preset`` (and ``overrides``)."""
    rows = {}
    for method in methods:
        over = method_params(method, overrides)
        row = train_speed(method, preset, data, train_steps, **over)
        est = make_policy(method, preset=preset, seed=0, verbose=False, device="cpu",
                          **{**method_params(method, TINY), **over}).fit(data)
        row["predict_ms"] = predict_speed(est, data, predict_steps)
        rows[method] = row
    return rows


def _print_rows(rows: dict[str, dict[str, float]], title: str) -> None:
    print(f"\n{title}")
    print(f"| method | params | train step (ms) | train samples/s | predict per env step (ms) |")
    print("|---|---|---|---|---|")
    for method, r in rows.items():
        stages = [k[:-3] for k in r if k.endswith("_ms") and k != "predict_ms"]
        ms = ", ".join(f"{k} {r[k + '_ms']:.1f}" if len(stages) > 1 else f"{r[k + '_ms']:.1f}"
                       for k in stages)
        sps = ", ".join(f"{r[k + '_samples_per_s']:,.0f}" for k in stages)
        print(f"| {method} | {r['params'] / 1e6:.2f}M | {ms} | {sps} | {r['predict_ms']:.2f} |")


def equal_dp(preset: str) -> dict[str, int]:
    """LeRobot's DP executes at most ``horizon - n_obs_steps + 1`` actions of a chunk (7 of 8 at
    the cpu preset): in the comparison ours does the same, so that both plan as often."""
    cfg = make_policy("dp", preset=preset)._resolved_config()
    return {"n_action_steps": min(cfg["n_action_steps"],
                                  cfg["horizon"] - cfg["n_obs_steps"] + 1)}


def comparison_sizes(preset: str) -> dict[str, dict]:
    """This project's DP (with :func:`equal_dp`) and ACT sizes at ``preset``, for LeRobot."""
    dp = make_policy("dp", preset=preset, **equal_dp(preset))
    act = make_policy("act", preset=preset)
    dcfg, acfg = dp._resolved_config(), act._resolved_config()
    keys_dp = ("n_obs_steps", "horizon", "n_action_steps", "down_dims", "kernel_size",
               "n_groups", "step_embed_dim", "num_train_timesteps", "num_inference_steps",
               "batch_size")
    keys_act = ("horizon", "n_action_steps", "dim_model", "n_heads", "dim_feedforward",
                "n_encoder_layers", "n_decoder_layers", "n_vae_encoder_layers", "latent_dim",
                "dropout", "kl_weight", "batch_size")
    return {"dp": {k: dcfg[k] for k in keys_dp}, "act": {k: acfg[k] for k in keys_act}}


def _run_json(cmd: list[str], env: dict | None = None) -> list[dict]:
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:2])} failed:\n{res.stderr[-3000:]}")
    return [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]


def lerobot_comparison(python: str, preset: str, data: Dataset, threads: int, train_steps: int,
                       predict_steps: int) -> None:
    """Ours here, ours under the LeRobot venv's torch, and LeRobot's, at equal sizes."""
    here = Path(__file__).resolve()
    sizes = comparison_sizes(preset)
    ours = method_rows(["dp", "act"], preset, data, train_steps, predict_steps,
                       **equal_dp(preset))
    env = {**os.environ, "PYTHONPATH": str(here.parents[1]), "OMP_NUM_THREADS": str(threads)}
    ours_there = {r.pop("method"): r for r in _run_json(
        [python, str(here), "--ours-json", "--preset", preset, "--threads", str(threads),
         "--train-steps", str(train_steps), "--predict-steps", str(predict_steps)], env)}
    theirs = {r["policy"]: r for r in _run_json(
        [python, str(here.with_name("lerobot_speed.py")), "--sizes", json.dumps(sizes),
         "--threads", str(threads), "--train-steps", str(train_steps), "--episode",
         str(predict_steps)], env)}
    first = next(iter(theirs.values()))
    print(f"\nLeRobot {first['lerobot']} (torch {first['torch']}) against this project at equal "
          f"sizes ({preset} preset; DP with {equal_dp(preset)}): "
          f"ms, and LeRobot's time / ours")
    print("| policy | params ours / LeRobot | train step: ours (torch here) | ours (LeRobot's "
          "torch) | LeRobot | ratio | predict per env step: ours (here) | ours (LeRobot's "
          "torch) | LeRobot | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in ("dp", "act"):
        a, b, c = ours[name], ours_there[name], theirs[name]
        print(f"| {name} | {a['params'] / 1e6:.2f}M / {c['params'] / 1e6:.2f}M | "
              f"{a['train_ms']:.1f} | {b['train_ms']:.1f} | {c['train_ms']:.1f} | "
              f"{c['train_ms'] / b['train_ms']:.2f}x | {a['predict_ms']:.2f} | "
              f"{b['predict_ms']:.2f} | {c['predict_ms']:.2f} | "
              f"{c['predict_ms'] / b['predict_ms']:.2f}x |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--length", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--train-steps", type=int, default=10)
    ap.add_argument("--predict-steps", type=int, default=96,
                    help="env steps of the episode that predict is timed over")
    ap.add_argument("--methods", nargs="*", default=list(METHODS))
    ap.add_argument("--lerobot-python", help="python of a venv with lerobot 0.4.4")
    ap.add_argument("--ours-json", action="store_true",
                    help="only print this project's DP and ACT rows of the comparison as JSON "
                         "(what --lerobot-python runs in LeRobot's interpreter)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    data = synthetic_pusht_like(args.episodes, args.length)
    if args.ours_json:
        rows = method_rows(["dp", "act"], args.preset, data, args.train_steps,
                           args.predict_steps, **equal_dp(args.preset))
        for method, row in rows.items():
            print(json.dumps({"method": method, **row}))
        return
    est = CAMP(preset=args.preset, seed=0, verbose=False, device="cpu", **TINY_CAMP).fit(data)
    n_params = sum(p.numel() for p in est.model_.head.parameters())
    print(f"preset={args.preset} threads={args.threads} torch={torch.__version__} "
          f"head params={n_params / 1e6:.2f}M horizon={est.config_['horizon']} "
          f"n_action_steps={est.config_['n_action_steps']} "
          f"DDIM steps={est.config_['num_inference_steps']}")
    inf = inference(est, args.length, args.repeat)
    period_ms = 100.0  # 10 Hz
    print(f"memory step:                 {inf['memory_step_ms']:.3f} ms")
    print(f"action chunk (DDIM):         {inf['chunk_ms']:.2f} ms "
          f"(eager, untraced: {inf['chunk_eager_ms']:.2f} ms)")
    print(f"predict, per env step @10:   {inf['predict_ms_per_step_at_10']:.2f} ms "
          f"({100 * inf['predict_ms_per_step_at_10'] / period_ms:.1f}% of a 10 Hz period)")
    print(f"predict, per env step @1000: {inf['predict_ms_per_step_at_1000']:.2f} ms")
    print(f"re-encode whole history @10 / @1000 (contrast): "
          f"{inf['rerun_history_ms_at_10']:.2f} / {inf['rerun_history_ms_at_1000']:.2f} ms")
    if args.methods:
        rows = method_rows(args.methods, args.preset, data, args.train_steps, args.predict_steps)
        _print_rows(rows, f"every method at the {args.preset} preset (batch of the preset)")
    if args.lerobot_python:
        lerobot_comparison(args.lerobot_python, args.preset, data, args.threads,
                           args.train_steps, args.predict_steps)


if __name__ == "__main__":
    main()
