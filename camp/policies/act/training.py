"""ACT's training: L1 on the action chunk plus ``kl_weight`` times the CVAE's KL term.

A step draws ``batch_size`` samples (flat steps); the target is the chunk ``a_t .. a_{t+H-1}``
(the expert's labels in noise-injected demonstrations), and the slots past the episode end
(padded with the last action by :mod:`camp.data.flat`) are masked out of the L1 loss and the
CVAE encoder, as in the reference. ``z`` is drawn from the posterior by reparameterization
(from the trainer's generator). AdamW at a constant learning rate (``lr_backbone`` for the image
trunk) with gradient-norm clipping, as in the reference; no EMA.

Dropout draws from torch's global generator: the training runs inside ``fork_rng`` seeded by
``seed`` (the caller's stream is untouched) and that generator's state is part of the saved
state, so a resumed fit ends with the same weights.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from camp.progress import progress_bar
from camp.training import RunningMean, Trainer, adamw


class ACTTrainer(Trainer):
    """Runs ACT's one stage (parameters as :class:`camp.training.Trainer`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        data = self.data
        # steps from each flat step to its episode's end: which chunk slots are padding
        left = np.concatenate([np.arange(n, 0, -1) for n in data.lengths])
        self.steps_left = torch.as_tensor(left, device=data.actions.device)

    def loss(self, pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(L1, KL)`` of the samples at flat steps ``pos``."""
        net, data = self.net, self.data
        target = data.chunks[pos]
        pad = torch.arange(target.shape[1], device=pos.device)[None] >= self.steps_left[pos, None]
        low = data.lowdim[pos]
        mu, logvar = net.latent(low, target, pad)
        eps = torch.randn(mu.shape, generator=self.gen).to(mu)
        z = mu + torch.exp(0.5 * logvar) * eps
        pred = net(low, {k: data.images[k][pos] for k in net.image_keys}, z, self.gen)
        keep = (~pad).to(pred.dtype)[..., None]
        l1 = ((pred - target).abs() * keep).sum() / (keep.sum() * pred.shape[-1])
        kl = (-0.5 * (1 + logvar - mu ** 2 - logvar.exp())).sum(-1).mean()
        return l1, kl

    def train(self, steps: int, seed: int) -> None:
        """Train for ``steps`` steps (resuming a saved state of this fit if there is one)."""
        net, cfg = self.net, self.cfg
        backbone = net.backbone_parameters()
        ids = {id(p) for p in backbone}
        groups = [{"params": [p for p in net.parameters() if id(p) not in ids], "lr": cfg["lr"]}]
        if backbone:
            groups.append({"params": backbone, "lr": cfg["lr_backbone"]})
        opt = adamw(groups, lr=cfg["lr"], weight_decay=cfg["weight_decay"])
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda step: 1.0)
        mean = RunningMean()
        saved = self.state.take("head") if self.state is not None else None
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            start = 0
            if saved is not None:
                start = self._restore(saved, opt, sched, mean)
                torch.set_rng_state(saved["dropout_rng"])
            net.train()
            bar = progress_bar(range(start, steps), desc="train act", disable=not self.verbose,
                               leave=False, initial=start, total=steps)
            for step in bar:
                l1, kl = self.loss(self._random_steps())
                loss = l1 + float(cfg["kl_weight"]) * kl
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), float(cfg["grad_clip_norm"]))
                opt.step()
                sched.step()
                mean.add(**{"train/loss_l1": l1.item(), "train/loss_kl": kl.item(),
                            "train/loss": loss.item()})
                self._log_if_due("train", step, steps, mean, sched, bar, ("l1", "train/loss_l1"))
                self._save_if_due("head", step + 1, opt, sched, mean,
                                  dropout_rng=torch.get_rng_state())
        net.eval()
