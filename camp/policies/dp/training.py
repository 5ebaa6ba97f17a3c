"""Training a diffusion action head: the DDPM loss on action chunks, EMA weights for inference.

The head steps form one optimizer run with one cosine schedule. Parameter groups: the head's
(:meth:`DiffusionNetwork.head_parameters`), the shared encoders', and whatever a subclass adds
(CAMP's LSTM at ``alpha * lr``). EMA of all weights (power ``ema_power``) runs over the head
steps and gives the inference weights.

A step draws ``batch_size`` samples (flat step indices); the condition is the observation
features of each sample's history ``o_{t-n+1} .. o_t`` (with ``obs_noise`` on its low-dim
parts, where set: :func:`obs_noise_std`) and a subclass's context (CAMP's memory code). While
the encoders are frozen (CAMP's warm-up) the features come without gradients, or from
:attr:`HeadTrainer.feat_cache` when a subclass filled it (never with ``obs_noise``).

A subclass (:class:`camp.policies.camp.training.MemoryTrainer`) changes a step through
:meth:`HeadTrainer._batch` (which samples, and the context and extra loss) and adds stages of
its own; anything a later step depends on must be in the saved state
(:meth:`camp.training.Trainer._save_if_due` and ``_restore``, and the ``_extra_state`` /
``_restore_extra`` hooks).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Any, Sequence

import torch

from camp.data.flat import FlatData, part_columns
from camp.policies.dp.modeling import DiffusionNetwork
from camp.progress import progress_bar
from camp.train_state import TrainState
from camp.training import MetricLogger, RunningMean, Trainer, adamw, cosine_schedule


def obs_noise_std(noise: dict[str, float] | None, data: FlatData) -> torch.Tensor | None:
    """Per-column std ``(D_lowdim,)`` of the training-time noise on the low-dim observation,
    from ``{part: std}`` (normalized units, where every part spans ``[-1, 1]``); None without.
    A key ``"part[i:j]"`` names columns ``i .. j-1`` of a part alone (Push-T's ``"state[0:2]"``
    is the pusher's position, the rest of the state the blocks).

    Why: a policy that sees its own hand's recent path can often read the next target off it
    and ignore the scene (the "copycat" shortcut of behaviour cloning from histories); noise on
    the proprioception makes that cue unreliable, so the object poses have to carry the plan.
    """
    if not noise:
        return None
    std = torch.zeros(data.lowdim.shape[1], dtype=data.lowdim.dtype, device=data.lowdim.device)
    for key, value in noise.items():
        lo, hi = part_columns(key, data.lowdim_columns, "obs_noise")
        std[lo:hi] = float(value)
    return std


@dataclass
class HeadBatch:
    """The samples of one head step.

    Attributes
    ----------
    pos
        Flat step indices ``(B,)``.
    frozen
        Whether the encoders are frozen this step (features without gradients).
    context
        What the head's condition gets besides the observations (CAMP's memory code), or None.
    loss
        A loss added to the action loss (CAMP's VQ loss), or None.
    targets, weights
        The chunks the head learns to denoise ``(B, L, A)`` and the weights of their slots
        ``(L,)`` (PTP's past and future actions); None: the future chunks at ``pos``, unweighted.
    aux
        Whatever the subclass wants back in :meth:`HeadTrainer._record`.
    """

    pos: torch.Tensor
    frozen: bool = False
    context: torch.Tensor | None = None
    loss: torch.Tensor | None = None
    targets: torch.Tensor | None = None
    weights: torch.Tensor | None = None
    aux: dict[str, Any] = field(default_factory=dict)


class HeadTrainer(Trainer):
    """Runs the head training of one fit on a :class:`DiffusionNetwork` (parameters as
    :class:`camp.training.Trainer`)."""

    def __init__(self, net: DiffusionNetwork, data: FlatData, cfg: dict[str, Any], seed: int,
                 logger: MetricLogger, verbose: bool, state: TrainState | None = None) -> None:
        super().__init__(net, data, cfg, seed, logger, verbose, state)
        self.feat_cache: torch.Tensor | None = None
        self.obs_noise_std = obs_noise_std(cfg.get("obs_noise"), data)

    def _extra_state(self) -> dict[str, Any]:
        """What a subclass adds to the saved state of the head stage."""
        return {}

    def _restore_extra(self, saved: dict[str, Any]) -> None:
        """Restore what :meth:`_extra_state` saved."""

    # --- pieces -------------------------------------------------------------------------------
    def _encode(self, pos: torch.Tensor, keys: Sequence[str]) -> dict[str, torch.Tensor]:
        d = self.data
        return self.net.encode(d.lowdim[pos], {k: d.images[k][pos] for k in keys}, self.gen)

    def _param_groups(self, memory_lr_scale: float) -> list[dict[str, Any]]:
        """The optimizer's parameter groups: the head's and the encoders'."""
        net, cfg = self.net, self.cfg
        groups = [{"params": net.head_parameters(), "lr": cfg["lr"]}]
        enc = net.encoder_parameters()
        if enc:
            groups.append({"params": enc, "lr": cfg["lr"]})
        return groups

    def _before_head(self, saved: dict[str, Any] | None, start: int, frozen_steps: int,
                     stage: str) -> None:
        """Called once the weights are in place and before the EMA starts (CAMP freezes its
        memory and fills caches here)."""

    def _batch(self, step: int, frozen_steps: int) -> HeadBatch:
        """The samples of head step ``step``."""
        return HeadBatch(self._random_steps())

    def _record(self, batch: HeadBatch) -> dict[str, float]:
        """Metrics of a finished step besides the action loss."""
        return {}

    def _log_extra(self, metrics: dict[str, float]) -> None:
        """Add to the metrics of a log line."""

    def _history_features(self, pos: torch.Tensor, frozen: bool) -> torch.Tensor:
        """Observation features ``(B, n_obs_steps, F)`` of the histories ending at ``pos``,
        with ``obs_noise`` on their low-dim parts where it is set."""
        net = self.net
        hist = self.data.history[pos]  # (B, n_obs)
        if self.obs_noise_std is None and self.feat_cache is not None and frozen:
            return self.feat_cache[hist]
        encode = self._encode if self.obs_noise_std is None else self._encode_noisy
        with torch.no_grad() if frozen else contextlib.nullcontext():
            feats = net.obs_features(encode(hist.reshape(-1), net.image_keys))
        return feats.unflatten(0, hist.shape)

    def _encode_noisy(self, pos: torch.Tensor, keys: Sequence[str]) -> dict[str, torch.Tensor]:
        """:meth:`_encode` with Gaussian noise of ``obs_noise_std`` on the low-dim columns."""
        d = self.data
        low = d.lowdim[pos]
        low = low + torch.randn(low.shape, generator=self.gen).to(low) * self.obs_noise_std
        return self.net.encode(low, {k: d.images[k][pos] for k in keys}, self.gen)

    # --- the stage ------------------------------------------------------------------------------
    def train_head(self, steps: int, frozen_steps: int = 0, memory_lr_scale: float = 1.0,
                   stage: str = "dp"):
        """Train the action head (and the encoders, and a subclass's parts once unfrozen) on
        ``L_DP`` plus a subclass's loss.

        Parameters
        ----------
        steps
            Head steps.
        frozen_steps
            Steps with the encoders and memory frozen (CAMP's warm-up; 0 for DP).
        memory_lr_scale
            The memory's learning rate relative to ``lr`` (CAMP's ``alpha``).
        stage
            Name of the schedule, for the progress bar.

        Returns
        -------
        diffusers.training_utils.EMAModel
            The EMA whose weights are the inference weights.
        """
        from diffusers.training_utils import EMAModel

        net, cfg, data = self.net, self.cfg, self.data
        groups = self._param_groups(memory_lr_scale)
        for g in groups:
            for p in g["params"]:
                p.requires_grad_(True)
        opt = adamw(groups, lr=cfg["lr"], weight_decay=cfg["weight_decay"],
                    betas=tuple(cfg["adam_betas"]))
        sched = cosine_schedule(opt, cfg["lr_warmup_steps"], steps)
        saved = self.state.take("head") if self.state is not None else None
        start = 0
        if saved is not None:  # the weights first: the frozen-memory caches come from them
            self.net.load_state_dict(saved["net"])
            start = int(saved["step"])
        self._before_head(saved, start, frozen_steps, stage)
        ema = EMAModel(net.parameters(), decay=0.9999, use_ema_warmup=True, inv_gamma=1.0,
                       power=cfg["ema_power"], foreach=True)
        mean = RunningMean()
        if saved is not None:
            self._restore(saved, opt, sched, mean)
            ema.load_state_dict(saved["ema"])
            self._restore_extra(saved)
        net.train()
        bar = progress_bar(range(start, steps), desc=f"train head ({stage})",
                           disable=not self.verbose, leave=False, initial=start, total=steps)
        for step in bar:
            batch = self._batch(step, frozen_steps)
            cond = net.condition(self._history_features(batch.pos, batch.frozen), batch.context)
            targets = data.chunks[batch.pos] if batch.targets is None else batch.targets
            loss_dp = net.head.loss(targets, cond, self.gen, batch.weights)
            loss = loss_dp if batch.loss is None else loss_dp + batch.loss
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            ema.step(net.parameters())
            if self.snapshot is not None:
                self.snapshot(step + 1, ema)
            mean.add(**{"train/loss_dp": loss_dp.item(), **self._record(batch)})
            self._log_if_due("train", step, steps, mean, sched, bar, ("dp", "train/loss_dp"),
                             {"train/frozen": float(batch.frozen)}, self._log_extra)
            self._save_if_due("head", step + 1, opt, sched, mean, ema=ema.state_dict(),
                              **self._extra_state())
        return ema
