"""The diffusion-head estimators: what Diffusion Policy, CAMP and the history baselines share,
and the Diffusion Policy baseline itself.

:class:`DiffusionEstimator` holds the parameters of the observation encoders, the head and its
training, fits the head (:class:`camp.policies.dp.training.HeadTrainer`), and runs inference;
:class:`DiffusionPolicy` is it with Diffusion Policy's observation history. CAMP
(:class:`camp.policies.camp.policy.CAMP`) adds its memory through the hooks ``_context`` and
``_remember``, so the comparison isolates the memory: same encoder, same head, same training.

Inference. Each call to ``predict`` is one env step. The observation history keeps the features
of the last ``n_obs_steps - 1`` observations (before the episode start padded with ``o_0``, as in
training). When a row's action queue is empty, DDIM samples a chunk of ``horizon`` actions from
the condition and the queue takes its first ``n_action_steps``; the action returned is the
queue's head. The state holds the observation history, the queue and the step counter (and a
subclass's: CAMP's LSTM state), per row, as numpy arrays.

Randomness at inference. ``deterministic=True`` draws each chunk's initial noise from a
generator seeded by ``(seed, t, noise_key)`` of that row: the same observations give the same
actions, in a batch or alone, before and after save/load. ``state["noise_key"]`` (0 unless set)
tells episodes apart: with one key for all, every episode would draw the same noise at the same
step and so make the same choice wherever the demonstrations were multimodal (which goal
first). :meth:`camp.base.RolloutPolicy.reset` takes the episode seed as the key, and the
evaluator passes it. ``deterministic=False`` draws from the estimator's own generator (seeded
by ``seed`` at fit/load), so rollouts differ.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

from camp.base import BasePolicy
from camp.data.flat import lowdim_columns
from camp.policies.camp.configuration import MEMORY_LEGACY_DEFAULTS, MEMORY_PARAMS, MemoryParams
from camp.policies.dp.configuration import LEGACY_DEFAULTS, PRESETS, head_steps, validate
from camp.policies.dp.modeling import DiffusionNetwork
from camp.policies.dp.training import HeadTrainer


def _seed_for(seed: int, t: int, key: int = 0, sample: int = 0) -> int:
    entropy = [int(seed) & 0xFFFFFFFF, int(t)]
    if key or sample:
        entropy.append(int(key) & 0xFFFFFFFF)
    if sample:
        entropy.append(int(sample))
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0] % (2 ** 63 - 1))


@dataclass(eq=False, repr=False)
class DiffusionEstimator(BasePolicy):
    """A policy with a diffusion action head (parameters of :class:`camp.base.BasePolicy`, and:)

    Parameters
    ----------
    n_obs_steps
        Observation steps the head sees (CAMP 1, DP 2).
    lowdim_encoder, lowdim_feature_dim
        ``"identity"`` or ``"mlp"`` for the state/proprioception path, and the MLP's width.
    image_feature_dim, encoder_width, num_keypoints, image_crop, image_size
        Image encoder: output size, first-stage channels (64 = ResNet-18), spatial-softmax
        keypoints, crop fraction (random in training, central at inference; 1 = none), and the
        side the images are resized to first (None: as recorded).
    obs_noise
        Training-time Gaussian noise on low-dim parts of the head's observations, ``{part:
        std}`` in normalized units (each part spans ``[-1, 1]``), e.g. ``{"proprio": 0.1}``,
        or a part's columns alone, ``{"state[0:2]": 0.1}``; None: none. Against the copycat
        shortcut (the next target read off the hand's own path, the scene ignored). Never at
        inference, never on a memory's inputs.
    relative_actions
        Observation columns that the head's chunks are relative to, in the first as many action
        dimensions: ``"proprio[0:3]"`` on Memory-Manip-Bench (the TCP target minus the TCP at
        the chunk's first step), ``"state[0:2]"`` for Push-T's pusher; None: absolute chunks.
        ``predict`` returns absolute targets either way (:mod:`camp.data.flat`, "Relative
        chunks", says why it can help a pick's precision).
    relative_obs
        Extra inputs of the low-dim path: ``{"state[0:3]": "proprio[0:3]"}`` appends the first
        columns minus the second (a cube's position minus the TCP's), min-max normalized over
        the demonstrations; None: none. The observation the policy takes is unchanged.
    horizon, n_action_steps
        Chunk length ``H`` and how many of its actions are executed before resampling.
    down_dims, step_embed_dim, kernel_size, n_groups
        U-Net size.
    num_train_timesteps, num_inference_steps
        DDPM and DDIM steps.
    ddim_spacing
        Where the DDIM steps sit among the training timesteps: ``"leading"`` (diffusers'
        default: with 100 and 16 steps the first is t = 90, so sampling starts from noise the
        network was trained to see at t = 90) or ``"trailing"`` (the first is t = 99).
    prediction_type
        What the head's U-Net predicts: ``"epsilon"`` (the noise, Diffusion Policy's) or
        ``"sample"`` (the clean chunk; :class:`camp.nn.diffusion.DiffusionHead` says why).
    warmup_steps, finetune_steps
        Head steps: ``warmup_steps + finetune_steps`` (CAMP's frozen warm-up and finetuning).
    lr, weight_decay, adam_betas
        AdamW learning rate, weight decay and betas of the head training.
    batch_size
        Samples per head step.
    lr_warmup_steps, ema_power, log_every
        Cosine warm-up steps, EMA power, metric interval.
    """

    n_obs_steps: int | None = None
    lowdim_encoder: str | None = None
    lowdim_feature_dim: int | None = None
    image_feature_dim: int | None = None
    encoder_width: int | None = None
    num_keypoints: int | None = None
    image_crop: float | None = None
    image_size: int | None = None
    obs_noise: dict | None = None
    relative_actions: str | None = None
    relative_obs: dict | None = None
    horizon: int | None = None
    n_action_steps: int | None = None
    down_dims: tuple | None = None
    step_embed_dim: int | None = None
    kernel_size: int | None = None
    n_groups: int | None = None
    num_train_timesteps: int | None = None
    num_inference_steps: int | None = None
    ddim_spacing: str | None = None
    prediction_type: str | None = None
    warmup_steps: int | None = None
    finetune_steps: int | None = None
    lr: float | None = None
    weight_decay: float | None = None
    adam_betas: tuple | None = None
    batch_size: int | None = None
    lr_warmup_steps: int | None = None
    ema_power: float | None = None
    log_every: int | None = None

    _presets = PRESETS
    _legacy_defaults = {**LEGACY_DEFAULTS, **MEMORY_LEGACY_DEFAULTS}
    _special = ("n_obs_steps",)
    _transient = ("_noise_gen", "_fast_head")
    _kept_on_reset = ("noise_key",)
    _default_n_obs_steps = 1
    _trainer = HeadTrainer
    _network_class = DiffusionNetwork

    # --- configuration and training ------------------------------------------------------------
    def _configure(self, cfg: dict[str, Any]) -> None:
        cfg["n_obs_steps"] = int(self._default_n_obs_steps if self.n_obs_steps is None
                                 else self.n_obs_steps)
        cfg["down_dims"] = [int(d) for d in cfg["down_dims"]]
        validate(cfg)

    @staticmethod
    def _ema_weights(net: DiffusionNetwork, ema: Any) -> dict[str, torch.Tensor]:
        """Put the EMA (inference) weights into ``net``; returns the training weights."""
        raw_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        ema.copy_to(net.parameters())
        return raw_state

    def _train(self, trainer: HeadTrainer
               ) -> tuple[dict[str, torch.Tensor], dict[str, float], int]:
        steps = head_steps(trainer.cfg)
        ema = trainer.train_head(steps, 0, 1.0, self._method)
        return self._ema_weights(trainer.net, ema), dict(trainer.summary), steps

    # --- inference -------------------------------------------------------------------------------
    def _init_inference(self) -> None:
        self._noise_gen = torch.Generator().manual_seed(int(self.seed) + 1)
        self._fast_head = None  # traced on first use (after fit/load the weights are final)

    def _head_forward(self) -> Callable | None:
        """The traced U-Net forward on CPU (batch-1 inference is dominated by per-op overhead),
        eager elsewhere or when tracing fails."""
        if self._fast_head is None:
            self._fast_head = False
            if self.device_.type == "cpu":
                try:
                    self._fast_head = self.model_.head.traced_forward()
                except Exception as e:  # tracing is an optimisation: fall back to eager
                    warnings.warn(f"tracing the diffusion head failed ({e}); using eager mode")
        return self._fast_head or None

    def initial_state(self, n: int = 1) -> dict[str, np.ndarray]:
        """A fresh state for ``n`` rows (what ``predict(state=None)`` starts from)."""
        self._check_fitted()
        cfg = self.config_
        a = self.spec_["action_dim"]
        state = {"t": np.zeros(n, np.int64), "queue": np.zeros((n, cfg["n_action_steps"], a),
                                                               np.float32),
                 "queue_len": np.zeros(n, np.int64), "noise_key": np.zeros(n, np.int64)}
        if cfg["n_obs_steps"] > 1:
            state["obs_hist"] = np.zeros((n, cfg["n_obs_steps"] - 1,
                                          self.model_.obs_feature_dim), np.float32)
        return state

    def _noise(self, rows: np.ndarray, t: np.ndarray, keys: np.ndarray,
               deterministic: bool, sample: int = 0) -> torch.Tensor:
        """Initial noise of the chunks of ``rows``; ``sample`` > 0 draws another candidate of
        the same step (PTP's verification)."""
        shape = (self.model_.head.horizon, self.spec_["action_dim"])
        if deterministic:
            out = [torch.randn(shape, generator=torch.Generator().manual_seed(
                _seed_for(self.seed, int(t[r]), int(keys[r]), sample))) for r in rows]
            noise = torch.stack(out)
        else:
            noise = torch.randn((len(rows),) + shape, generator=self._noise_gen)
        return noise.to(self.device_)

    def _sample_chunk(self, rows: np.ndarray, cond: torch.Tensor, state: dict[str, np.ndarray],
                      deterministic: bool) -> torch.Tensor:
        """The normalized future actions ``(R, horizon, A)`` planned for ``rows`` by DDIM."""
        noise = self._noise(rows, state["t"], state["noise_key"], deterministic)
        return self.model_.head.sample(cond, noise, self._head_forward())

    def _absolute(self, chunk: torch.Tensor, low: torch.Tensor) -> np.ndarray:
        """Raw absolute actions ``(R, horizon, A)`` of normalized chunks, given the normalized
        low-dim observations ``(R, D)`` they were planned from (relative chunks add back the
        reference columns)."""
        ref = self.spec_.get("relative_reference")
        if ref is None:
            return self.normalizer_.unnormalize("action", chunk).cpu().numpy()
        part, i, j = ref
        lo, hi = lowdim_columns(self.spec_["obs"], self.spec_["lowdim_keys"])[part]
        now = self.normalizer_.unnormalize(part, low[:, lo:hi])[:, i:j]
        raw = self.normalizer_.unnormalize("chunk", chunk)
        raw[..., : j - i] += now[:, None, :]
        return raw.cpu().numpy()

    def _context(self, enc: dict[str, torch.Tensor], state: dict[str, np.ndarray],
                 t: np.ndarray) -> torch.Tensor | None:
        """What the head's condition gets besides the observation history at this step (CAMP:
        the memory code after one LSTM step); updates ``state``."""
        return None

    def _remember(self, enc: dict[str, torch.Tensor], action: np.ndarray,
                  state: dict[str, np.ndarray]) -> None:
        """Keep what the next step needs of this one's executed ``action`` (CAMP: the memory's
        next input)."""

    def _advance(self, obs: Any, state: dict[str, np.ndarray] | None, episode_start: Any,
                 deterministic: bool, executed: Any
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        self._check_fitted()
        net, cfg = self.model_, self.config_
        low, images, n, batched = self._obs_tensors(obs)
        state = self._start(state, n, episode_start)
        t = state["t"]
        dev = self.device_
        with torch.inference_mode():
            enc = net.encode(low, images)
            feats = net.obs_features(enc)
            if cfg["n_obs_steps"] > 1:
                prev = torch.as_tensor(state["obs_hist"], device=dev)
                first = torch.as_tensor(t == 0, device=dev)
                prev = torch.where(first[:, None, None], feats[:, None].expand_as(prev), prev)
                hist = torch.cat([prev, feats[:, None]], dim=1)
                state["obs_hist"] = hist[:, 1:].cpu().numpy()
            else:
                hist = feats[:, None]
            context = self._context(enc, state, t)
            if executed is not None:
                action = self._executed(executed, n)
                state["queue_len"][:] = 0  # the plan is stale once someone else acted
                need = np.zeros(0, np.int64)
            else:
                need = np.nonzero(state["queue_len"] == 0)[0]
            if len(need):
                rows = torch.as_tensor(need, device=dev)
                cond = net.condition(hist[rows], None if context is None else context[rows])
                chunk = self._sample_chunk(need, cond, state, deterministic)
                raw = self._absolute(chunk, low[rows])
                state["queue"][need] = raw[:, : cfg["n_action_steps"]]
                state["queue_len"][need] = cfg["n_action_steps"]
            if executed is None:
                action = state["queue"][:, 0].copy()
                state["queue"] = np.roll(state["queue"], -1, axis=1)
                state["queue_len"] = state["queue_len"] - 1
            self._remember(enc, action, state)
        state["t"] = t + 1
        return (action if batched else action[0]), state


@dataclass(eq=False, repr=False)
class DiffusionPolicy(MemoryParams, DiffusionEstimator):
    """The memoryless Diffusion Policy baseline (Chi et al.): CAMP's encoder and head, no
    memory, two observation steps; the head trains for ``warmup_steps + finetune_steps`` steps.

    Parameters are :class:`DiffusionEstimator`'s; CAMP's memory parameters are accepted and
    ignored (so that one ``--set`` applies to both methods of a comparison), except
    ``use_memory=True``, which is refused.
    """

    _method = "dp"
    _default_n_obs_steps = 2
    _special = DiffusionEstimator._special + ("use_memory",)
    _ignored = MEMORY_PARAMS

    def _configure(self, cfg: dict[str, Any]) -> None:
        if self.use_memory:
            raise ValueError("DiffusionPolicy has no memory (use_memory=True): use camp.CAMP")
        super()._configure(cfg)

    @classmethod
    def _upgrade_state(cls, state: dict[str, torch.Tensor], version: int
                       ) -> dict[str, torch.Tensor]:
        # format 1 saved DP as a memoryless CAMP, whose network held the memory's target dims
        if version == 1:
            state = {k: v for k, v in state.items() if k != "target_dims"}
        return state
