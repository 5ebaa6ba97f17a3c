"""Training: the dataset as flat tensors, memory pretraining, head training under each schedule.

Data layout. All episodes are concatenated into flat per-step tensors (normalized low-dim
observations, ``uint8`` images, normalized actions, action chunks, memory targets); an episode is
a ``(start, length)`` slice. Row ``t`` of an episode pairs the observation before action ``t``
with that action.

* Action chunk at ``t``: ``a_t .. a_{t+H-1}``, past the episode end padded with the last action
  (the robot holds its final target), as Diffusion Policy pads. In noise-injected (DART-style)
  demonstrations the chunk holds the expert's actions (``Episode.label_actions``), while the
  memory's inputs and reconstruction targets stay the executed ``actions``: the head learns the
  expert's correction, the memory remembers what the robot really did.
* Observation history at ``t``: ``o_{t-n+1} .. o_t``, before the episode start padded with
  ``o_0``.
* Memory target at ``t``: the coefficients of the edge-padded past window (see
  :mod:`camp.memory`).

Memory pretraining is BPTT over whole episodes, a batch of ``memory_batch_size`` episodes per
step. Head training samples ``batch_size`` (episode, t) pairs per step. While the memory is
frozen its hidden states do not change, so they are computed once for every step of every
episode and looked up (and so are the observation features when the encoder is frozen and
there is no random crop). While the memory trains, each step runs the LSTM over
``memory_batch_size`` whole episodes and draws the ``batch_size`` samples from their steps, so
that the action loss reaches the memory through time.

Schedules (``cfg["schedule"]``), head steps ``W = warmup_steps``, ``F = finetune_steps``:

``staged``   pretrain; W steps with LSTM + encoders frozen; F steps unfrozen, LSTM lr * alpha.
``joint``    no pretraining; W + F steps, everything trained from scratch at the full lr.
``freeze``   pretrain; W + F steps with the memory frozen throughout.
``finetune`` pretrain; W + F steps unfrozen from the first, LSTM lr * alpha.

All head schedules spend the same W + F head steps, so the ablations compare at equal budget.
The head steps form one optimizer run with one cosine schedule; the memory's parameter group is
in it from the start (at ``alpha * lr``) and simply has no gradients while frozen. EMA of all
weights (power ``ema_power``) runs over the head steps and gives the inference weights.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from camp.memory import consistency_loss, past_windows, reconstruction_loss
from camp.network import PolicyNetwork
from camp.normalize import Normalizer
from camp.train_state import TrainState
from camp.vq import perplexity, usage

SCHEDULES = ("staged", "joint", "freeze", "finetune")

# ------------------------------------------------------------------------------------------------
# observations


def infer_obs_spec(obs: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """Kind, per-step shape and layout of each observation part of an episode.

    ``uint8`` arrays with 3 per-step dims are images (``hwc`` when the last dim is 1, 3 or 4,
    else ``chw``); 1-D per-step arrays are low-dimensional.
    """
    spec = {}
    for key, arr in obs.items():
        arr = np.asarray(arr)
        per = tuple(int(s) for s in arr.shape[1:])
        if arr.dtype == np.uint8 and len(per) == 3:
            layout = "hwc" if per[-1] in (1, 3, 4) else "chw"
            spec[key] = {"kind": "image", "shape": per, "layout": layout}
        elif len(per) <= 1:
            spec[key] = {"kind": "lowdim", "shape": per or (1,), "layout": None}
        else:
            raise ValueError(f"observation part '{key}' has per-step shape {per}: expected a "
                             f"vector (D,) or a uint8 image (H, W, C)")
    return spec


def default_memory_image_keys(image_keys: Sequence[str]) -> list[str]:
    """The memory's cameras: every camera that is not a wrist view (method.md: the memory sees
    the fixed third-person view only)."""
    return [k for k in image_keys if "wrist" not in k.lower()]


def to_chw(images: np.ndarray, layout: str) -> np.ndarray:
    """``(..., H, W, C)`` -> ``(..., C, H, W)`` when the layout is ``hwc``."""
    if layout == "hwc":
        return np.moveaxis(images, -1, -3)
    return images


def episode_obs(ep: Any) -> dict[str, np.ndarray]:
    """Observation parts of an episode, ``T`` rows each (an array observation is ``state``)."""
    obs = ep.obs if isinstance(ep.obs, dict) else {"state": np.asarray(ep.obs)}
    t = len(ep.actions)
    return {k: np.asarray(v)[:t] for k, v in obs.items()}


# ------------------------------------------------------------------------------------------------
# flat data


@dataclass
class FlatData:
    """The dataset as flat per-step tensors (see the module docstring)."""

    lowdim: torch.Tensor
    images: dict[str, torch.Tensor]
    actions: torch.Tensor
    chunks: torch.Tensor
    targets: torch.Tensor | None
    history: torch.Tensor
    starts: np.ndarray
    lengths: np.ndarray

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def n_episodes(self) -> int:
        return len(self.starts)

    def sequences(self, episodes: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat indices ``(N, T_max)`` of whole episodes (padded by repeating the last step) and
        the mask of real steps."""
        lengths = self.lengths[list(episodes)]
        t_max = int(lengths.max())
        t = np.arange(t_max)[None, :]
        idx = self.starts[list(episodes)][:, None] + np.minimum(t, lengths[:, None] - 1)
        dev = self.actions.device
        return (torch.as_tensor(idx, device=dev),
                torch.as_tensor(t < lengths[:, None], device=dev))


def build_flat_data(episodes: Sequence[Any], obs_spec: dict, lowdim_keys: Sequence[str],
                    image_keys: Sequence[str], normalizer: Normalizer, horizon: int,
                    n_obs_steps: int, net: PolicyNetwork | None, device: torch.device
                    ) -> FlatData:
    """Normalize and flatten the episodes; memory targets come from ``net``'s basis."""
    low, imgs, acts, chunks, targets, hist = [], {k: [] for k in image_keys}, [], [], [], []
    starts, lengths, offset = [], [], 0
    basis = net.memory.basis if net is not None and net.memory is not None else None
    target_dims = net.target_dims.cpu() if basis is not None else None
    for ep in episodes:
        obs = episode_obs(ep)
        t_len = len(ep.actions)
        if t_len == 0:
            continue
        a = torch.as_tensor(normalizer.normalize("action", ep.actions))
        labels = a if ep.expert_actions is None else torch.as_tensor(
            normalizer.normalize("action", ep.expert_actions))
        parts = [normalizer.normalize(k, obs[k].reshape(t_len, -1)) for k in lowdim_keys]
        low.append(torch.as_tensor(np.concatenate(parts, axis=1) if parts
                                   else np.zeros((t_len, 0), np.float32)))
        for k in image_keys:
            imgs[k].append(torch.as_tensor(np.ascontiguousarray(
                to_chw(obs[k], obs_spec[k]["layout"]))))
        acts.append(a)
        steps = torch.arange(t_len)
        ci = (steps[:, None] + torch.arange(horizon)[None, :]).clamp(max=t_len - 1)
        chunks.append(labels[ci])
        hi = (steps[:, None] + torch.arange(-n_obs_steps + 1, 1)[None, :]).clamp(min=0)
        hist.append(hi + offset)
        if basis is not None:
            windows = past_windows(a[:, target_dims], basis.window)
            targets.append(basis.coefficients(windows.to(basis.basis.device)).cpu())
        starts.append(offset)
        lengths.append(t_len)
        offset += t_len
    if not acts:
        raise ValueError("the dataset holds no steps: every episode is empty")
    return FlatData(
        lowdim=torch.cat(low).to(device), images={k: torch.cat(v).to(device) for k, v in imgs.items()},
        actions=torch.cat(acts).to(device), chunks=torch.cat(chunks).to(device),
        targets=torch.cat(targets).to(device) if targets else None,
        history=torch.cat(hist).to(device), starts=np.asarray(starts), lengths=np.asarray(lengths))


# ------------------------------------------------------------------------------------------------
# logging


class MetricLogger:
    """Namespaced metrics to ``metrics.jsonl`` in the run folder (when there is one) and to
    ``history`` (a list of records kept on the estimator)."""

    def __init__(self, run_dir: Path | None, history: list[dict]) -> None:
        self.run_dir, self.history = run_dir, history
        self._file = None
        if run_dir is not None:
            run_dir.mkdir(parents=True, exist_ok=True)
            self._file = open(run_dir / "metrics.jsonl", "a")

    def log(self, stage: str, step: int, metrics: dict[str, float]) -> None:
        rec = {"stage": stage, "step": int(step), **{k: float(v) for k, v in metrics.items()},
               "time": time.time()}
        self.history.append(rec)
        if self._file is not None:
            self._file.write(json.dumps(rec) + "\n")
            self._file.flush()

    def reset(self, records: list[dict]) -> None:
        """Replace the metrics so far with ``records`` (a resumed fit drops the lines logged after
        its saved state)."""
        self.history[:] = list(records)
        if self._file is not None:
            self._file.close()
            path = self.run_dir / "metrics.jsonl"
            path.write_text("".join(json.dumps(r) + "\n" for r in self.history))
            self._file = open(path, "a")

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class _Mean:
    """Running means of scalars between two log lines."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.n: dict[str, int] = {}

    def add(self, **values: float) -> None:
        for k, v in values.items():
            self.sums[k] = self.sums.get(k, 0.0) + float(v)
            self.n[k] = self.n.get(k, 0) + 1

    def pop(self) -> dict[str, float]:
        out = {k: self.sums[k] / self.n[k] for k in self.sums}
        self.sums, self.n = {}, {}
        return out

    def state(self) -> dict[str, dict]:
        return {"sums": dict(self.sums), "n": dict(self.n)}

    def load(self, state: dict[str, dict]) -> None:
        self.sums, self.n = dict(state["sums"]), dict(state["n"])


# ------------------------------------------------------------------------------------------------
# the trainer


def _cosine(optimizer: torch.optim.Optimizer, warmup: int, total: int):
    from diffusers.optimization import get_cosine_schedule_with_warmup

    return get_cosine_schedule_with_warmup(optimizer, min(warmup, max(total // 10, 1)), total)


def _adamw(params: Any, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """AdamW with the fused kernel where this torch has it (CPU since 2.4), else ``foreach``.

    Why: the update is a visible share of a small U-Net's step on one CPU thread. Per-tensor
    (the CPU default) and ``foreach`` both run ~6 ops per parameter tensor; fused runs one pass:
    49 -> 43 ms per step at batch 64 for the ``cpu`` preset's U-Net (``foreach`` vs fused).
    """
    try:
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, foreach=True)


class Trainer:
    """Runs the stages of one fit on a :class:`PolicyNetwork`.

    Parameters
    ----------
    net, data, cfg
        The network, the flat dataset and the resolved hyperparameters.
    seed
        Seeds the data order (numpy Generator) and the training noise (torch Generator).
    logger
        Where metrics go.
    verbose
        Progress bars when true.
    state
        Saves the trainer's state now and then, and holds a loaded one to resume from
        (:mod:`camp.train_state`); None trains without saving.
    """

    def __init__(self, net: PolicyNetwork, data: FlatData, cfg: dict[str, Any], seed: int,
                 logger: MetricLogger, verbose: bool, state: TrainState | None = None) -> None:
        self.net, self.data, self.cfg = net, data, cfg
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.logger, self.verbose = logger, verbose
        self.summary: dict[str, Any] = {}
        self.state = state

    # --- saved state ---------------------------------------------------------------------------
    def _save_if_due(self, stage: str, step: int, opt: torch.optim.Optimizer, sched: Any,
                     mean: _Mean, force: bool = False, **extra: Any) -> None:
        if self.state is None or not (force or self.state.due()):
            return
        self.state.save(stage, step, {
            "net": self.net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
            "mean": mean.state(), "rng": self.rng.bit_generator.state,
            "gen": self.gen.get_state(), "summary": dict(self.summary),
            "history": list(self.logger.history), **extra})

    def _restore(self, saved: dict[str, Any], opt: torch.optim.Optimizer, sched: Any,
                 mean: _Mean) -> int:
        """Load a saved state into the trainer; returns the step to go on from."""
        self.net.load_state_dict(saved["net"])
        opt.load_state_dict(saved["opt"])
        sched.load_state_dict(saved["sched"])
        mean.load(saved["mean"])
        self.rng.bit_generator.state = saved["rng"]
        self.gen.set_state(saved["gen"])
        self.summary = dict(saved["summary"])
        self.logger.reset(saved["history"])
        if self.verbose:
            print(f"[camp] resuming {saved['stage']} at step {saved['step']} from "
                  f"{self.state.path}")
        return int(saved["step"])

    # --- pieces -------------------------------------------------------------------------------
    def _encode(self, pos: torch.Tensor, keys: Sequence[str]) -> dict[str, torch.Tensor]:
        d = self.data
        return self.net.encode(d.lowdim[pos], {k: d.images[k][pos] for k in keys}, self.gen)

    def _sample_episodes(self) -> list[int]:
        n, b = self.data.n_episodes, int(self.cfg["memory_batch_size"])
        return list(self.rng.choice(n, size=b, replace=n < b))

    def _memory_forward(self, episodes: Sequence[int]
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        idx, mask = self.data.sequences(episodes)
        flat = idx.reshape(-1)
        enc = self._encode(flat, self.net.memory_image_keys)
        x = self.net.memory_input(enc, self.data.actions[flat]).unflatten(0, idx.shape)
        return self.net.memory(x), idx, mask

    def _memory_losses(self, h: torch.Tensor, idx: torch.Tensor, mask: torch.Tensor
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        mem = self.net.memory
        coef = mem.coefficients(h)
        rec = reconstruction_loss(coef, self.data.targets[idx], mem.basis.weights, mask)
        if float(self.cfg["lambda_cons"]) > 0:
            cons = consistency_loss(mem.basis.reconstruct(coef), self.cfg["cons_offsets"], mask)
        else:
            cons = rec.new_zeros(())
        return rec, cons

    @torch.no_grad()
    def all_hidden(self, chunk: int = 32) -> torch.Tensor:
        """``h_t`` of every step of every episode, flat ``(S, d_h)`` (no gradients)."""
        was = self.net.training
        self.net.eval()
        out = torch.empty(self.data.n_steps, self.cfg["hidden_dim"], device=self.data.actions.device)
        for s in range(0, self.data.n_episodes, chunk):
            eps = list(range(s, min(s + chunk, self.data.n_episodes)))
            h, idx, mask = self._memory_forward(eps)
            out[idx[mask]] = h[mask]
        self.net.train(was)
        return out

    @torch.no_grad()
    def dataset_rec_loss(self, chunk: int = 32) -> float:
        """Mean ``L_rec`` over every step of the dataset with the current weights."""
        was = self.net.training
        self.net.eval()
        total, count = 0.0, 0
        for s in range(0, self.data.n_episodes, chunk):
            eps = list(range(s, min(s + chunk, self.data.n_episodes)))
            h, idx, mask = self._memory_forward(eps)
            rec, _ = self._memory_losses(h, idx, mask)
            n = int(mask.sum())
            total += float(rec) * n
            count += n
        self.net.train(was)
        return total / max(count, 1)

    @torch.no_grad()
    def _all_obs_features(self, chunk: int = 512) -> torch.Tensor:
        was = self.net.training
        self.net.eval()
        feats = []
        for s in range(0, self.data.n_steps, chunk):
            pos = torch.arange(s, min(s + chunk, self.data.n_steps), device=self.data.actions.device)
            feats.append(self.net.obs_features(self._encode(pos, self.net.image_keys)))
        self.net.train(was)
        return torch.cat(feats)

    # --- stage 1 -------------------------------------------------------------------------------
    def pretrain(self, steps: int) -> None:
        """Memory pretraining on ``L_rec + lambda_cons L_cons`` (LSTM, readout, encoders)."""
        if self.state is not None and self.state.resumes_after("pretrain"):
            return
        saved = self.state.take("pretrain") if self.state is not None else None
        net, cfg = self.net, self.cfg
        params = net.memory_parameters() + net.readout_parameters() + net.encoder_parameters()
        for p in params:
            p.requires_grad_(True)
        opt = _adamw(params, lr=cfg["pretrain_lr"], weight_decay=cfg["weight_decay"])
        sched = _cosine(opt, cfg["lr_warmup_steps"], steps)
        mean = _Mean()
        start = 0 if saved is None else self._restore(saved, opt, sched, mean)
        if saved is not None and saved.get("complete"):
            return
        net.train()
        bar = tqdm(range(start, steps), desc="pretrain memory", disable=not self.verbose,
                   leave=False, initial=start, total=steps)
        for step in bar:
            h, idx, mask = self._memory_forward(self._sample_episodes())
            rec, cons = self._memory_losses(h, idx, mask)
            loss = rec + float(cfg["lambda_cons"]) * cons
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            mean.add(**{"pretrain/loss_rec": rec.item(), "pretrain/loss_cons": cons.item(),
                        "pretrain/loss": loss.item()})
            if (step + 1) % cfg["log_every"] == 0 or step + 1 == steps:
                m = mean.pop()
                m["pretrain/lr"] = sched.get_last_lr()[0]
                self.logger.log("pretrain", step + 1, m)
                bar.set_postfix(rec=f"{m['pretrain/loss_rec']:.4f}")
            self._save_if_due("pretrain", step + 1, opt, sched, mean)
        self.summary["pretrain_final_loss_rec"] = self.dataset_rec_loss()
        self.logger.log("pretrain", steps, {"pretrain/dataset_loss_rec":
                                            self.summary["pretrain_final_loss_rec"]})
        self._save_if_due("pretrain", steps, opt, sched, mean, force=True, complete=True)

    # --- stage 2/3 -----------------------------------------------------------------------------
    def _set_memory_trainable(self, flag: bool) -> None:
        for p in self.net.memory_parameters() + self.net.encoder_parameters():
            p.requires_grad_(flag)

    def train_head(self, steps: int, frozen_steps: int, memory_lr_scale: float, stage: str):
        """Train the action head (and, once unfrozen, memory and encoders) on ``L_DP + L_VQ``.

        Returns the EMA helper whose weights are the inference weights.
        """
        from diffusers.training_utils import EMAModel

        net, cfg, data = self.net, self.cfg, self.data
        use_mem = net.use_memory
        for p in net.readout_parameters():
            p.requires_grad_(False)  # no reconstruction loss after pretraining
        groups = [{"params": net.head_parameters(), "lr": cfg["lr"]}]
        enc = net.encoder_parameters()
        if enc:
            groups.append({"params": enc, "lr": cfg["lr"]})
        if use_mem:
            groups.append({"params": net.memory_parameters(), "lr": cfg["lr"] * memory_lr_scale})
        for g in groups:
            for p in g["params"]:
                p.requires_grad_(True)
        opt = _adamw(groups, lr=cfg["lr"], weight_decay=cfg["weight_decay"])
        sched = _cosine(opt, cfg["lr_warmup_steps"], steps)
        saved = self.state.take("head") if self.state is not None else None
        start = 0
        if saved is not None:  # the weights first: the frozen-memory caches come from them
            self.net.load_state_dict(saved["net"])
            start = int(saved["step"])

        h_cache = feat_cache = None
        if use_mem:
            still_frozen = frozen_steps > start
            if (net.vq is not None and saved is None) or still_frozen:
                h_all = self.all_hidden()
                if net.vq is not None and saved is None:
                    net.vq.init_from(h_all, self.gen)
                if still_frozen:
                    h_cache = h_all
                    if float(cfg["image_crop"]) >= 1.0 or not net.image_keys:
                        feat_cache = self._all_obs_features()
            self._set_memory_trainable(not still_frozen)
            if stage != "joint" and saved is None:  # a `joint` memory's readout never trained
                self.summary["rec_loss_before_finetune"] = self.dataset_rec_loss()
        ema = EMAModel(net.parameters(), decay=0.9999, use_ema_warmup=True, inv_gamma=1.0,
                       power=cfg["ema_power"], foreach=True)
        mean = _Mean()
        codes_seen: list[torch.Tensor] = []
        if saved is not None:
            self._restore(saved, opt, sched, mean)
            ema.load_state_dict(saved["ema"])
            codes_seen = list(saved["codes_seen"])
        net.train()
        bar = tqdm(range(start, steps), desc=f"train head ({stage})", disable=not self.verbose,
                   leave=False, initial=start, total=steps)
        b = int(cfg["batch_size"])
        for step in bar:
            frozen = use_mem and step < frozen_steps
            if use_mem and step == frozen_steps and frozen_steps > 0:
                self._set_memory_trainable(True)
                h_cache = feat_cache = None
                self.logger.log("train", step, {"train/unfrozen": 1.0})
            code = vq_loss = idx = None
            if use_mem:
                if frozen:
                    pos = torch.as_tensor(self.rng.integers(0, data.n_steps, b),
                                          device=data.actions.device)
                    h = h_cache[pos]
                else:
                    hs, sidx, smask = self._memory_forward(self._sample_episodes())
                    valid = smask.nonzero()
                    pick = torch.as_tensor(self.rng.integers(0, len(valid), b),
                                           device=valid.device)
                    rows, cols = valid[pick, 0], valid[pick, 1]
                    pos, h = sidx[rows, cols], hs[rows, cols]
                code, vq_loss, idx = net.memory_code(h)
            else:
                pos = torch.as_tensor(self.rng.integers(0, data.n_steps, b),
                                      device=data.actions.device)
            hist = data.history[pos]  # (B, n_obs)
            if feat_cache is not None and frozen:
                feats = feat_cache[hist]
            elif frozen:
                with torch.no_grad():
                    feats = net.obs_features(self._encode(hist.reshape(-1), net.image_keys))
                feats = feats.unflatten(0, hist.shape)
            else:
                feats = net.obs_features(self._encode(hist.reshape(-1), net.image_keys))
                feats = feats.unflatten(0, hist.shape)
            cond = net.condition(feats, code)
            loss_dp = net.head.loss(data.chunks[pos], cond, self.gen)
            loss = loss_dp if vq_loss is None else loss_dp + vq_loss
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            ema.step(net.parameters())
            vals = {"train/loss_dp": loss_dp.item()}
            if vq_loss is not None and net.vq is not None:
                vals["train/loss_vq"] = vq_loss.item()
                codes_seen.append(idx.detach().reshape(-1).cpu())
            mean.add(**vals)
            if (step + 1) % cfg["log_every"] == 0 or step + 1 == steps:
                m = mean.pop()
                m["train/lr"] = sched.get_last_lr()[0]
                if codes_seen:
                    seen = torch.cat(codes_seen)
                    m["train/perplexity"] = perplexity(seen, net.vq.num_codes)
                    m["train/codebook_usage"] = usage(seen, net.vq.num_codes)
                    codes_seen = []
                self.logger.log("train", step + 1, {"train/frozen": float(frozen), **m})
                bar.set_postfix(dp=f"{m['train/loss_dp']:.4f}")
            self._save_if_due("head", step + 1, opt, sched, mean, ema=ema.state_dict(),
                              codes_seen=list(codes_seen))
        return ema
