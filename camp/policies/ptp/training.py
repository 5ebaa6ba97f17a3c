"""PTP's head training: Diffusion Policy's, on chunks of past and future actions.

A sample at step ``t`` of an episode denoises ``[a_{t-P} .. a_{t-1}, a_t .. a_{t+H-1}]``: the
executed past actions of its observation window (edge-padded with ``a_0`` before the start,
where the window's observations are padded with ``o_0``) and the future chunk (the expert's
labels in noise-injected demonstrations). The past slots weigh ``past_action_weight`` in the
loss (see :mod:`camp.policies.ptp.configuration`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from camp.policies.dp.training import HeadBatch, HeadTrainer


class PTPTrainer(HeadTrainer):
    """Runs PTP's head training (parameters as :class:`HeadTrainer`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        data, cfg = self.data, self.cfg
        dev = data.actions.device
        # each flat step's time in its episode: which past slots fall before the start
        self.step_in_episode = torch.as_tensor(
            np.concatenate([np.arange(n) for n in data.lengths]), device=dev)
        past, future = self.net.past_steps, int(cfg["horizon"])
        self.weights = torch.cat([torch.full((past,), float(cfg["past_action_weight"])),
                                  torch.ones(future)]).to(dev)

    def _batch(self, step: int, frozen_steps: int) -> HeadBatch:
        data, net = self.data, self.net
        pos = self._random_steps()
        past = data.actions[data.history[pos][:, :-1]]  # (B, P, A)
        targets = torch.cat([past, data.chunks[pos]], dim=1)
        context = None
        if self.cfg["past_action_input"]:
            valid = net.past_valid(self.step_in_episode[pos])
            context = net.past_context(past, valid)
        return HeadBatch(pos, context=context, targets=targets, weights=self.weights)
