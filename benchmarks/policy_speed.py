"""Speed of a CAMP policy on CPU: inference per step and per chunk, and training throughput.

Prints, for a ``state`` policy of the chosen preset (Push-T-sized: 5-D state, 2-D action,
300-step episodes, synthetic smooth demonstrations - the speed does not depend on what the data
mean):

* the per-step memory update (encode + one LSTM step + VQ + code MLP),
* one action chunk (16 DDIM steps of the head, batch 1; traced U-Net as ``predict`` uses it on
  CPU, and eager for comparison),
* the amortized cost per env step of ``predict`` (memory every step, a chunk every
  ``n_action_steps`` steps), and what share of a 10 Hz control period that is,
* that CAMP's per-step cost does not grow with the episode (measured at steps 10 and 1000),
  unlike a policy that re-encodes its growing observation history every step (the same LSTM
  run over the whole history, shown for contrast),
* training samples per second of each stage (memory pretraining, frozen warm-up, finetuning,
  and the DP baseline).

Run: ``OMP_NUM_THREADS=1 python benchmarks/policy_speed.py --threads 1`` (numbers are noisy on
a machine that others share; say so when you report them).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from camp import CAMP, DiffusionPolicy
from camp.data import Dataset, Episode
from camp.data.flat import build_flat_data, fit_normalizer
from camp.policies.camp.training import MemoryTrainer
from camp.policies.dp.training import HeadTrainer
from camp.training import MetricLogger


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


def _time(fn, repeat: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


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

        out["memory_step_ms"] = 1e3 * _time(memory_step, repeat * 10)
        feats = net.obs_features(net.encode(low, {}))
        h, _ = net.memory.step(net.memory_input(net.encode(low, {}), a), state)
        code, _, _ = net.memory_code(h)
        cond = net.condition(feats[:, None], code)
        noise = torch.randn(1, est.config_["horizon"], 2)
        out["chunk_eager_ms"] = 1e3 * _time(lambda: net.head.sample(cond, noise), repeat)
        fast = est._head_forward()  # what predict uses on CPU (traced U-Net)
        out["chunk_ms"] = 1e3 * _time(lambda: net.head.sample(cond, noise, fast), repeat)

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
            return 1e3 * _time(lambda: net.memory(x), max(repeat // 2, 3), warmup=1)

    out["rerun_history_ms_at_10"] = history_cost(10)
    out["rerun_history_ms_at_1000"] = history_cost(1000)
    return out


def training(est_cls, preset: str, data: Dataset, steps: int, seed: int = 0
             ) -> dict[str, float]:
    """Samples per second of each stage, timed over ``steps`` steps (after one warm-up step)."""
    est = est_cls(preset=preset, seed=seed, verbose=False)
    cfg = est._resolved_config()
    spec = est._data_spec(data, cfg)
    norm = fit_normalizer(data.episodes, spec["lowdim_keys"])
    spec["target_dims"] = norm.varying("action").tolist()
    net = est._build_network(cfg, spec, torch.device("cpu"))
    flat = build_flat_data(data.episodes, spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                           norm, cfg["horizon"], cfg["n_obs_steps"], net, torch.device("cpu"))
    trainer = MemoryTrainer if net.memory is not None else HeadTrainer
    tr = trainer(net, flat, cfg, seed, MetricLogger(None, []), False)
    out: dict[str, float] = {}
    b = cfg["batch_size"]
    mean_len = float(np.mean(flat.lengths))
    if net.memory is not None:
        mb = cfg["memory_batch_size"]
        t0 = time.perf_counter()
        tr.pretrain(1)
        t0 = time.perf_counter()
        tr.pretrain(steps)
        dt = (time.perf_counter() - t0) / steps
        out["pretrain_steps_per_s"] = 1 / dt
        out["pretrain_samples_per_s"] = mb * mean_len / dt  # (episode, t) reconstructions
        t0 = time.perf_counter()
        tr.train_head(steps + 1, steps + 1, cfg["alpha"], "warmup")
        dt = (time.perf_counter() - t0) / (steps + 1)
        out["warmup_samples_per_s"] = b / dt
        t0 = time.perf_counter()
        tr.train_head(steps, 0, cfg["alpha"], "finetune")
        dt = (time.perf_counter() - t0) / steps
        out["finetune_samples_per_s"] = b / dt
    else:
        t0 = time.perf_counter()
        tr.train_head(steps, 0, 1.0, "dp")
        dt = (time.perf_counter() - t0) / steps
        out["dp_samples_per_s"] = b / dt
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--length", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--train-steps", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    data = synthetic_pusht_like(args.episodes, args.length)
    est = CAMP(preset=args.preset, seed=0, verbose=False, device="cpu", pretrain_steps=1,
               warmup_steps=1, finetune_steps=1).fit(data)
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
    for cls in (CAMP, DiffusionPolicy):
        tr = training(cls, args.preset, data, args.train_steps)
        for k, v in tr.items():
            print(f"train {cls.__name__:>15} {k:<24} {v:,.0f}")


if __name__ == "__main__":
    main()
