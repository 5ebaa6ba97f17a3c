"""The CAMP estimator: Diffusion Policy's head conditioned on a memory of the robot's own past.

Everything it does beyond :class:`camp.policies.dp.policy.DiffusionEstimator` is here, in
:mod:`camp.policies.camp.modeling` (the memory in the network) and in
:mod:`camp.policies.camp.training` (memory pretraining and the schedules).

Inference. The memory advances one step per env step with the previous step's input
``(f(o_{t-1}), p_{t-1}, a_{t-1})`` (the start token at ``t = 0``) - O(1), whatever the episode
length - and its code ``m_t`` joins the head's condition when a chunk is sampled. The state the
caller carries adds the LSTM state ``h``, ``c`` and the pending memory input to the
diffusion estimator's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from camp.policies.camp import pretrained
from camp.policies.camp.configuration import PRESETS, MemoryParams, validate
from camp.policies.camp.modeling import CAMPNetwork
from camp.policies.camp.training import MemoryTrainer
from camp.policies.dp.configuration import head_steps
from camp.policies.dp.policy import DiffusionEstimator


def default_memory_image_keys(image_keys: list[str]) -> list[str]:
    """The memory's cameras: every camera that is not a wrist view (method.md: the memory sees
    the fixed third-person view only)."""
    return [k for k in image_keys if "wrist" not in k.lower()]


@dataclass(eq=False, repr=False)
class CAMP(MemoryParams, DiffusionEstimator):
    """Compressed Action Memory Policy (see ``spec/method.md``).

    Parameters
    ----------
    preset, seed, device, verbose, obs_keys
        See :class:`camp.base.BasePolicy`.
    n_obs_steps, lowdim_encoder, ..., log_every
        The encoders, head and head training: see :class:`DiffusionEstimator`.
    use_memory
        CAMP: True. False leaves the memoryless head (Diffusion Policy with one observation).
    hidden_dim, num_layers
        LSTM size ``d_h`` and depth.
    recon_target
        ``"dct"`` (paper), ``"dft"`` or ``"raw"``.
    num_coefficients
        ``K`` (clamped to the window).
    memory_window
        ``L``; None = the longest demonstration.
    gamma, lambda_cons, cons_offsets
        Frequency-weight decay, consistency weight and its offsets ``N``.
    vq, codebook_size, commitment, code_dim
        Vector quantizer switch, ``K_q``, ``beta``, memory-code size ``d_m``.
    code_norm
        LayerNorm at the end of ``g_xi``, so that the memory code reaches the head at the scale
        of the observation features (beyond the paper).
    code_dropout
        Probability that a head training sample gets a zero memory code in place of its own
        (beyond the paper; 0 = never). Why: a code that, with the observation, tells the
        training demonstrations apart lets the head fit them by heart (lower training loss,
        higher held-out loss than Diffusion Policy's); dropping it makes the head act from the
        observation too, as classifier-free guidance does with its condition. Inference always
        uses the code. Measured (``docs/results/swap_direct_diagnosis``): 0.5 on Swap-Direct
        narrows that gap (held-out / training loss 2.7 -> 1.9) but not CAMP's deficit to DP.
    rec_weight
        Weight of the memory's pretraining loss ``L_rec + lambda_cons L_cons`` kept in the
        head training while the memory trains (beyond the paper; 0 = the paper, which drops it
        after pretraining and freezes the readout). Why: once the head fits, the commitment term
        of ``L_VQ`` moves the LSTM far more than the action loss does, and the memory forgets
        how to recall the past; this holds it to that task.
    memory_image_keys
        Cameras the memory sees; None = every camera that is not a wrist view.
    schedule
        ``"staged"``, ``"joint"``, ``"freeze"`` or ``"finetune"`` (see
        :mod:`camp.policies.camp.training`).
    pretrain_steps, pretrain_lr
        Memory pretraining steps and learning rate.
    alpha
        The LSTM's learning-rate scale once unfrozen.
    memory_batch_size
        Episodes per memory step.
    """

    _method = "camp"
    _presets = PRESETS
    _special = DiffusionEstimator._special + ("use_memory",)
    _default_n_obs_steps = 1
    _trainer = MemoryTrainer
    _network_class = CAMPNetwork

    def _configure(self, cfg: dict[str, Any]) -> None:
        cfg["use_memory"] = True if self.use_memory is None else bool(self.use_memory)
        super()._configure(cfg)
        cfg["cons_offsets"] = [int(n) for n in cfg["cons_offsets"]]
        validate(cfg)

    def _data_spec(self, dataset: Any, cfg: dict[str, Any]) -> dict[str, Any]:
        """Adds the memory's cameras and its window ``L``."""
        spec = super()._data_spec(dataset, cfg)
        image_keys = spec["image_keys"]
        mem_keys = (list(cfg["memory_image_keys"]) if cfg["memory_image_keys"] is not None
                    else default_memory_image_keys(image_keys))
        bad = [k for k in mem_keys if k not in image_keys]
        if bad:
            raise ValueError(f"memory_image_keys {bad} are not camera parts; cameras: {image_keys}")
        spec["memory_image_keys"] = mem_keys
        spec["window"] = int(cfg["memory_window"] or spec["max_episode_length"])
        return spec

    def _train(self, trainer: MemoryTrainer
               ) -> tuple[dict[str, torch.Tensor], dict[str, float], int]:
        net, cfg = trainer.net, trainer.cfg
        steps = head_steps(cfg)
        if net.memory is None:
            ema = trainer.train_head(steps, 0, 1.0, "dp")
        else:
            sched = cfg["schedule"]
            if sched != "joint" and cfg["pretrain_steps"] > 0:
                trainer.pretrain(int(cfg["pretrain_steps"]))
            frozen = {"staged": int(cfg["warmup_steps"]), "joint": 0, "freeze": steps,
                      "finetune": 0}[sched]
            scale = 1.0 if sched == "joint" else float(cfg["alpha"])
            ema = trainer.train_head(steps, frozen, scale, sched)
        raw_state = self._ema_weights(net, ema)
        summary = dict(trainer.summary)
        if net.memory is not None:
            summary["rec_loss_after_training"] = trainer.dataset_rec_loss()
        return raw_state, summary, steps

    def _attach_pretraining(self, trainer: MemoryTrainer, cfg: dict[str, Any],
                            spec: dict[str, Any], data: Any, memory_from: Any) -> None:
        """The pretraining's setting key, for the ``pretrained_memory.pt`` the fit writes, and
        the file to take the pretraining from (:mod:`camp.policies.camp.pretrained`)."""
        from camp import distributed

        world = distributed.world_size()
        trainer.pretraining_key = lambda: {
            **pretrained.setting_key(self._method, int(self.seed), cfg, spec, data),
            "world_size": world}
        if memory_from is None:
            return
        if not cfg["use_memory"] or cfg["schedule"] == "joint" or int(cfg["pretrain_steps"]) <= 0:
            raise ValueError(f"this CAMP has no memory pretraining (use_memory "
                             f"{cfg['use_memory']}, schedule {cfg['schedule']!r}, pretrain_steps "
                             f"{cfg['pretrain_steps']}) to take from {memory_from}")
        trainer.memory_from = pretrained.resolve(memory_from)

    def _report(self, summary: dict[str, float]) -> None:
        if "rec_loss_after_training" not in summary:
            return
        before = summary.get("rec_loss_before_finetune", summary.get("pretrain_final_loss_rec"))
        mean = summary.get("rec_loss_mean_past")
        print(f"[camp] reconstruction loss before finetuning: "
              f"{before if before is None else round(before, 4)}, after: "
              f"{summary['rec_loss_after_training']:.4f}"
              + ("" if mean is None else f" (predicting the mean past: {mean:.4f})"))

    # --- inference: the memory's step -----------------------------------------------------------
    def initial_state(self, n: int = 1) -> dict[str, np.ndarray]:
        """A fresh state for ``n`` rows (what ``predict(state=None)`` starts from)."""
        state = super().initial_state(n)
        net, cfg = self.model_, self.config_
        if net.memory is not None:
            shape = (n, cfg["num_layers"], cfg["hidden_dim"])
            state["h"] = np.zeros(shape, np.float32)
            state["c"] = np.zeros(shape, np.float32)
            state["pending"] = np.zeros((n, net.memory.start_token.shape[0]), np.float32)
        return state

    def _context(self, enc: dict[str, torch.Tensor], state: dict[str, np.ndarray],
                 t: np.ndarray) -> torch.Tensor | None:
        """One LSTM step with the previous step's input (the start token at ``t = 0``); the
        memory code of ``h_t``."""
        net, dev = self.model_, self.device_
        if net.memory is None:
            return None
        first = torch.as_tensor(t == 0, device=dev)[:, None]
        pending = torch.as_tensor(state["pending"], device=dev)
        x = torch.where(first, net.memory.start_token[None].expand_as(pending), pending)
        hc = (torch.as_tensor(state["h"], device=dev).transpose(0, 1).contiguous(),
              torch.as_tensor(state["c"], device=dev).transpose(0, 1).contiguous())
        h, (hh, cc) = net.memory.step(x, hc)
        state["h"] = hh.transpose(0, 1).cpu().numpy()
        state["c"] = cc.transpose(0, 1).cpu().numpy()
        code, _, _ = net.memory_code(h)
        return code

    def _remember(self, enc: dict[str, torch.Tensor], action: np.ndarray,
                  state: dict[str, np.ndarray]) -> None:
        """The memory's next input: this step's features and executed action."""
        net = self.model_
        if net.memory is not None:
            a_norm = self.normalizer_.normalize("action", torch.as_tensor(action,
                                                                          device=self.device_))
            state["pending"] = net.memory_input(enc, a_norm).cpu().numpy()
