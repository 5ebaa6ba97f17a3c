"""The diffusion action head: DDPM training and DDIM sampling around a ConditionalUnet1D.

Schedulers come from ``diffusers`` (``DDPMScheduler`` for the training noise, ``DDIMScheduler``
for inference), with Diffusion Policy's settings: ``squaredcos_cap_v2`` betas, epsilon
prediction (or, as an option, the clean chunk itself: ``prediction_type="sample"``), samples clipped to ``[-1, 1]`` (actions are normalized to that range). Both share
the same beta schedule, so a network trained under DDPM noise is sampled by DDIM with fewer
steps (``eta = 0``, deterministic given the initial noise).
"""

from __future__ import annotations

import warnings
from typing import Callable, Sequence

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from torch import nn

from camp.nn.unet import ConditionalUnet1D


class DiffusionHead(nn.Module):
    """``eps_eta(a^k, c, k)`` with its noise schedules.

    Parameters
    ----------
    action_dim, horizon
        Shape of the action chunk ``(H, A)``.
    cond_dim
        Size of the conditioning vector.
    down_dims, step_embed_dim, kernel_size, n_groups
        U-Net size (see :class:`camp.unet.ConditionalUnet1D`).
    num_train_timesteps, num_inference_steps
        DDPM steps (training) and DDIM steps (inference).
    ddim_spacing
        diffusers' ``timestep_spacing`` of the DDIM steps: ``"leading"`` or ``"trailing"``.
    prediction_type
        What the U-Net predicts: ``"epsilon"`` (the noise; Diffusion Policy's) or ``"sample"``
        (the clean chunk). Why the option: with the noise as target, what a high-noise step
        says about the chunk (where to grasp) is the noise estimate's small remainder, and at
        a CPU budget the head learns it slowly; predicting the chunk makes every step a direct
        regression onto it, as ACT's is.
    """

    def __init__(self, action_dim: int, horizon: int, cond_dim: int,
                 down_dims: Sequence[int] = (256, 512, 1024), step_embed_dim: int = 128,
                 kernel_size: int = 5, n_groups: int = 8, num_train_timesteps: int = 100,
                 num_inference_steps: int = 16, ddim_spacing: str = "leading",
                 prediction_type: str = "epsilon") -> None:
        super().__init__()
        self.action_dim, self.horizon = action_dim, horizon
        self.unet = ConditionalUnet1D(action_dim, cond_dim, down_dims, step_embed_dim,
                                      kernel_size, n_groups)
        if horizon % self.unet.downsampling:
            raise ValueError(f"horizon {horizon} must be divisible by {self.unet.downsampling} "
                             f"(2 ** (len(down_dims) - 1)); change horizon or down_dims")
        if prediction_type not in ("epsilon", "sample"):
            raise ValueError(f"prediction_type must be 'epsilon' or 'sample', got "
                             f"{prediction_type!r}")
        self.prediction_type = prediction_type
        kw = dict(num_train_timesteps=num_train_timesteps, beta_schedule="squaredcos_cap_v2",
                  clip_sample=True, prediction_type=prediction_type)
        self.train_scheduler = DDPMScheduler(**kw)
        if ddim_spacing not in ("leading", "trailing"):
            raise ValueError(f"ddim_spacing must be 'leading' or 'trailing', got {ddim_spacing!r}")
        self.infer_scheduler = DDIMScheduler(set_alpha_to_one=True, steps_offset=0,
                                             timestep_spacing=ddim_spacing, **kw)
        self.infer_scheduler.set_timesteps(num_inference_steps)
        self.num_train_timesteps = num_train_timesteps

    def loss(self, actions: torch.Tensor, cond: torch.Tensor | None,
             generator: torch.Generator | None = None, weights: torch.Tensor | None = None
             ) -> torch.Tensor:
        """Score-matching loss ``E ||eps(a^k, c, k) - eps||^2`` for a batch of chunks ``(B, H, A)``
        (``prediction_type="sample"``: ``E ||x(a^k, c, k) - a||^2``).

        ``weights`` ``(H,)`` weighs the chunk's slots (a weighted mean; PTP weighs its past
        slots against the future ones); None is the plain mean.
        """
        b = actions.shape[0]
        noise = torch.randn(actions.shape, generator=generator).to(actions.device)
        k = torch.randint(0, self.num_train_timesteps, (b,), generator=generator).to(actions.device)
        noisy = self.train_scheduler.add_noise(actions, noise, k)
        pred = self.unet(noisy, k, cond)
        target = noise if self.prediction_type == "epsilon" else actions
        if weights is None:
            return ((pred - target) ** 2).mean()
        w = weights.to(pred)[None, :, None]
        return ((pred - target) ** 2 * w).sum() / (w.sum() * b * pred.shape[-1])

    @torch.no_grad()
    def sample(self, cond: torch.Tensor | None, noise: torch.Tensor,
               forward: Callable | None = None) -> torch.Tensor:
        """DDIM sampling from ``noise (B, H, A)`` under ``cond (B, C)``; returns ``(B, H, A)``.

        The FiLM parameters of all steps are computed once up front (see :mod:`camp.unet`).
        ``forward`` replaces ``unet.forward_film`` (e.g. the traced one of
        :meth:`traced_forward`).
        """
        sched = self.infer_scheduler
        timesteps = sched.timesteps.to(noise.device)
        films = self.unet.film_for_sampling(timesteps, cond)
        step = forward if forward is not None else self.unet.forward_film
        x = noise
        for i, t in enumerate(sched.timesteps):
            eps = step(x, films[i])
            x = sched.step(eps, t, x).prev_sample
        return x

    def traced_forward(self) -> Callable:
        """A TorchScript-traced, frozen ``forward_film`` for inference (the weights are baked in:
        trace again after they change). At batch 1 on CPU it runs the U-Net in about 60% of
        the eager time, because per-op Python overhead dominates there."""
        unet = self.unet

        class _Flat(nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.unet = unet

            def forward(self, x: torch.Tensor, *flat: torch.Tensor) -> torch.Tensor:
                pairs = [(flat[2 * i], flat[2 * i + 1]) for i in range(len(flat) // 2)]
                return self.unet.forward_film(x, pairs)

        dev = next(unet.parameters()).device
        cond_dim = unet._blocks[0].film_cond.in_features if unet._blocks[0].film_cond else 0
        x = torch.zeros(1, self.horizon, self.action_dim, device=dev)
        cond = torch.zeros(1, cond_dim, device=dev) if cond_dim else None
        with torch.no_grad(), warnings.catch_warnings():
            # torch.jit is deprecated in favour of torch.compile, which needs a compiler and
            # seconds to minutes of compilation; tracing still works and takes milliseconds.
            # The tracer also warns about GroupNorm's batch-size check, a no-op at inference.
            warnings.simplefilter("ignore")
            films = unet.film_for_sampling(self.infer_scheduler.timesteps[:1].to(dev), cond)[0]
            flat = [t for pair in films for t in pair]
            module = torch.jit.freeze(torch.jit.trace(_Flat().eval(), (x, *flat)))

        def forward(x: torch.Tensor, pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
            return module(x, *[t for pair in pairs for t in pair])

        return forward
