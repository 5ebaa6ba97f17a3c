"""CAMP's training: memory pretraining, and the memory in the head training of each schedule.

Memory pretraining is BPTT over whole episodes, a batch of ``memory_batch_size`` episodes per
step, on ``L_rec + lambda_cons L_cons`` (LSTM, readout, encoders). The memory targets at ``t``
are the coefficients of the edge-padded past window (see :mod:`camp.nn.memory`).

Head training is Diffusion Policy's (:class:`camp.policies.dp.training.HeadTrainer`) with the
memory code in the condition and ``L_VQ`` added to ``L_DP``. While the memory is frozen its
hidden states do not change, so they are computed once for every step of every episode and
looked up (and so are the observation features when the encoder is frozen and there is no
random crop). While the memory trains, each step runs the LSTM over ``memory_batch_size`` whole
episodes and draws the ``batch_size`` samples from their steps, so that the action loss reaches
the memory through time.
With ``code_dropout`` > 0 each head sample's code is zeroed with that probability (beyond the
paper: the head must act from the observation too, rather than fit the training demonstrations
through their codes).
With ``rec_weight`` > 0 the memory keeps its pretraining loss while it trains with the head:
``rec_weight * (L_rec + lambda_cons L_cons)`` over the episodes of the step joins ``L_DP + L_VQ``
and the readout trains at the LSTM's learning rate (beyond the paper, which drops ``L_rec`` after
pretraining; why: at the end of the frozen warm-up the commitment term of ``L_VQ`` pulls the
LSTM about 30 times harder than ``L_DP`` (``scripts/memory_gradients.py``), and on Swap-Direct
the memory's recall of the past coarsens from 41 to 76 px during finetuning).

Schedules (``cfg["schedule"]``), head steps ``W = warmup_steps``, ``F = finetune_steps``:

``staged``   pretrain; W steps with LSTM + encoders frozen; F steps unfrozen, LSTM lr * alpha.
``joint``    no pretraining; W + F steps, everything trained from scratch at the full lr.
``freeze``   pretrain; W + F steps with the memory frozen throughout.
``finetune`` pretrain; W + F steps unfrozen from the first, LSTM lr * alpha.

All head schedules spend the same W + F head steps, so the ablations compare at equal budget.
The memory's parameter group is in the head's optimizer from the start (at ``alpha * lr``) and
simply has no gradients while frozen.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Sequence

import torch

from camp.nn.memory import consistency_loss, reconstruction_loss
from camp.nn.vq import perplexity, usage
from camp.policies.camp import pretrained
from camp.policies.dp.training import HeadBatch, HeadTrainer
from camp.progress import progress_bar
from camp.training import RunningMean, adamw, cosine_schedule

#: a memory pretraining that ends at this share of the mean past's ``L_rec`` or above has learned
#: nothing (a working one ends far below: Multi-Goals 5 against 63, Find-Track-v1 72 against 114)
MEMORY_LEARNED_NOTHING = 0.9


class MemoryTrainer(HeadTrainer):
    """Runs the stages of one CAMP fit on a :class:`camp.policies.camp.modeling.CAMPNetwork`
    (parameters as :class:`HeadTrainer`). Without a memory (``use_memory=False``) it trains
    the head as Diffusion Policy's trainer does."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.h_cache: torch.Tensor | None = None
        self.codes_seen: list[torch.Tensor] = []
        # the pretraining's setting key, a callable (:mod:`camp.policies.camp.pretrained`; set
        # by the estimator), and a pretrained-memory file to take the pretraining from
        self.pretraining_key = None
        self.memory_from: Path | None = None

    # --- pieces -------------------------------------------------------------------------------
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
    def mean_past_rec_loss(self) -> float:
        """``L_rec`` of a memory that predicts the dataset's mean past at every step, whatever
        happened: the level a pretraining that learned nothing ends at."""
        targets = self.data.targets
        mean = targets.mean(0, keepdim=True).expand_as(targets)
        return float(reconstruction_loss(mean, targets, self.net.memory.basis.weights))

    def _warn_if_memory_learned_nothing(self) -> None:
        """A memory whose pretraining ends near the mean past's ``L_rec`` holds nothing of the
        robot's own history, and CAMP then trains a memoryless policy (seen on Find-Track-v1's
        600-step episodes: one seed left the plateau after 1100 of 3000 steps, another never)."""
        final, mean = self.summary["pretrain_final_loss_rec"], self.summary["rec_loss_mean_past"]
        if final >= MEMORY_LEARNED_NOTHING * mean:
            msg = (f"memory pretraining ended at L_rec {final:.3g}, within "
                   f"{100 * (1 - MEMORY_LEARNED_NOTHING):.0f}% of what predicting the mean past "
                   f"gets ({mean:.3g}): the memory has not learned to reconstruct the robot's "
                   f"past, so this CAMP is memoryless in effect; train the memory longer (for "
                   f"example --set pretrain_steps={2 * int(self.cfg['pretrain_steps'])}) or try "
                   f"another seed")
            warnings.warn(msg, RuntimeWarning, stacklevel=2)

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

    def _set_memory_trainable(self, flag: bool) -> None:
        for p in self.net.memory_parameters() + self.net.encoder_parameters():
            p.requires_grad_(flag)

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
        opt = adamw(params, lr=cfg["pretrain_lr"], weight_decay=cfg["weight_decay"])
        sched = cosine_schedule(opt, cfg["lr_warmup_steps"], steps)
        mean = RunningMean()
        # taken before a saved state is loaded: a resumed fit starts from the same fresh
        # weights and streams as the one it resumes
        digest = pretrained.start_digest(net, self)
        if saved is None and self.memory_from is not None:
            self._take_pretraining(digest, steps, opt, sched, mean)
            return
        start = 0 if saved is None else self._restore(saved, opt, sched, mean)
        if saved is not None and saved.get("complete"):
            return
        net.train()
        bar = progress_bar(range(start, steps), desc="pretrain memory", disable=not self.verbose,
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
            self._log_if_due("pretrain", step, steps, mean, sched, bar, ("rec", "pretrain/loss_rec"))
            self._save_if_due("pretrain", step + 1, opt, sched, mean)
        self.summary["pretrain_final_loss_rec"] = self.dataset_rec_loss()
        self.summary["rec_loss_mean_past"] = self.mean_past_rec_loss()
        self.logger.log("pretrain", steps, {"pretrain/dataset_loss_rec":
                                            self.summary["pretrain_final_loss_rec"]})
        self._warn_if_memory_learned_nothing()
        self._write_pretraining(digest)
        self._save_if_due("pretrain", steps, opt, sched, mean, force=True, complete=True)

    def _write_pretraining(self, digest: str) -> None:
        """Keep the end of the pretraining in the run folder, for other fits to take."""
        if self.state is None or not self.state.writer or self.pretraining_key is None:
            return
        pretrained.save(self.state.path.parent / pretrained.FILE_NAME, self.pretraining_key(),
                        digest, self.net, self)

    def _take_pretraining(self, digest: str, steps: int, opt: torch.optim.Optimizer, sched: Any,
                          mean: RunningMean) -> None:
        """End the pretraining where ``memory_from``'s ended (the same setting and data, so the
        same weights and random streams that pretraining here would give)."""
        saved = pretrained.load(self.memory_from, self.pretraining_key(), digest)
        loaded = self.net.load_state_dict(saved["weights"], strict=False)
        lacking = set(pretrained.pretrained_state(self.net)) - set(saved["weights"])
        if loaded.unexpected_keys or lacking:
            raise ValueError(f"{self.memory_from} holds other modules than this network's "
                             f"memory and encoders: pretrain here (drop --memory-from)")
        self._restore_streams(saved)
        if self.verbose:
            print(f"[camp] memory pretraining taken from {self.memory_from} (this setting's, "
                  f"on these demos: as if pretrained here)")
        self._warn_if_memory_learned_nothing()
        self._write_pretraining(digest)
        self._save_if_due("pretrain", steps, opt, sched, mean, force=True, complete=True)

    # --- the memory in head training ----------------------------------------------------------
    def _param_groups(self, memory_lr_scale: float) -> list[dict[str, Any]]:
        """The head's and encoders' groups, and the LSTM's at ``lr * memory_lr_scale``; the
        readout is frozen unless ``rec_weight`` keeps the reconstruction loss, and then it joins
        the LSTM's group."""
        keep_rec = self._keeps_rec_loss()
        for p in self.net.readout_parameters():
            p.requires_grad_(keep_rec)
        groups = super()._param_groups(memory_lr_scale)
        self._memory_group = None  # its index, for the learning rate in the log
        if self.net.memory is not None:
            self._memory_group = len(groups)
            params = self.net.memory_parameters()
            if keep_rec:
                params = params + self.net.readout_parameters()
            groups.append({"params": params, "lr": self.cfg["lr"] * memory_lr_scale})
        return groups

    def _keeps_rec_loss(self) -> bool:
        return self.net.memory is not None and float(self.cfg["rec_weight"]) > 0.0

    def _before_head(self, saved: dict[str, Any] | None, start: int, frozen_steps: int,
                     stage: str) -> None:
        """Initialise the codebook from the memory's states, freeze the memory for the first
        ``frozen_steps`` and cache what does not change while it is frozen."""
        net, cfg = self.net, self.cfg
        self.h_cache = self.feat_cache = None
        self.codes_seen = []
        if net.memory is None:
            return
        still_frozen = frozen_steps > start
        if (net.vq is not None and saved is None) or still_frozen:
            h_all = self.all_hidden()
            if net.vq is not None and saved is None:
                net.vq.init_from(h_all, self.gen)
            if still_frozen:
                self.h_cache = h_all
                if float(cfg["image_crop"]) >= 1.0 or not net.image_keys:
                    self.feat_cache = self._all_obs_features()
        self._set_memory_trainable(not still_frozen)
        if stage != "joint" and saved is None:  # a `joint` memory's readout never trained
            self.summary["rec_loss_before_finetune"] = self.dataset_rec_loss()

    def _batch(self, step: int, frozen_steps: int) -> HeadBatch:
        """Samples with their memory codes: looked up in the cache while the memory is frozen,
        else from an LSTM run over whole episodes (gradients through time)."""
        net, data = self.net, self.data
        if net.memory is None:
            return super()._batch(step, frozen_steps)
        frozen = step < frozen_steps
        if step == frozen_steps and frozen_steps > 0:
            self._set_memory_trainable(True)
            self.h_cache = self.feat_cache = None
            self.logger.log("train", step, {"train/unfrozen": 1.0})
        if frozen:
            pos = self._random_steps()
            h = self.h_cache[pos]
        else:
            (hs, sidx, smask), pos, h = self.episode_batch()
        code, loss, idx = net.memory_code(h)
        aux = {"codes": idx, "loss_vq": loss}
        if not frozen and self._keeps_rec_loss():
            rec, cons = self._memory_losses(hs, sidx, smask)
            aux["loss_rec"] = rec
            loss = loss + float(self.cfg["rec_weight"]) * (
                rec + float(self.cfg["lambda_cons"]) * cons)
        p_drop = float(self.cfg["code_dropout"])
        if p_drop > 0.0:  # never draws when off, so runs without it keep their random stream
            keep = torch.rand(code.shape[0], generator=self.gen) >= p_drop
            code = code * keep.to(code)[:, None]
        return HeadBatch(pos, frozen, code, loss, aux=aux)

    def episode_batch(self) -> tuple[tuple[torch.Tensor, torch.Tensor, torch.Tensor],
                                     torch.Tensor, torch.Tensor]:
        """The LSTM over ``memory_batch_size`` whole episodes, ``(h, idx, mask)``, and
        ``batch_size`` of their steps drawn: flat step indices and their ``h_t``."""
        hs, sidx, smask = self._memory_forward(self._sample_episodes())
        valid = smask.nonzero()
        pick = torch.as_tensor(self.rng.integers(0, len(valid), int(self.cfg["batch_size"])),
                               device=valid.device)
        rows, cols = valid[pick, 0], valid[pick, 1]
        return (hs, sidx, smask), sidx[rows, cols], hs[rows, cols]

    def _record(self, batch: HeadBatch) -> dict[str, float]:
        out = {}
        if "loss_rec" in batch.aux:
            out["train/loss_rec"] = batch.aux["loss_rec"].item()
        if "loss_vq" in batch.aux and self.net.vq is not None:
            self.codes_seen.append(batch.aux["codes"].detach().reshape(-1).cpu())
            out["train/loss_vq"] = batch.aux["loss_vq"].item()
        return out

    def _log_extra(self, metrics: dict[str, float]) -> None:
        if getattr(self, "_memory_group", None) is not None:
            metrics["train/lr_memory"] = float(self.last_lrs[self._memory_group])
        if self.codes_seen:
            seen = torch.cat(self.codes_seen)
            metrics["train/perplexity"] = perplexity(seen, self.net.vq.num_codes)
            metrics["train/codebook_usage"] = usage(seen, self.net.vq.num_codes)
            self.codes_seen = []

    def _extra_state(self) -> dict[str, Any]:
        return {"codes_seen": list(self.codes_seen)}

    def _restore_extra(self, saved: dict[str, Any]) -> None:
        self.codes_seen = list(saved["codes_seen"])
