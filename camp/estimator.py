"""The estimators: :class:`CAMP` and the memoryless :class:`DiffusionPolicy` baseline.

Conventions (``spec/conventions.md``): scikit-learn's estimator contract (``__init__`` stores its
keyword arguments and nothing else; ``fit(dataset) -> self``; fitted attributes end in ``_``;
``get_params`` / ``set_params``; :class:`NotFittedError` before ``fit``) and Stable-Baselines3's
recurrent ``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``.

Every hyperparameter defaults to ``None``, meaning "the preset's value" (:mod:`camp.presets`);
an explicit value overrides the preset. ``DiffusionPolicy`` is the same estimator with the memory
switched off and Diffusion Policy's observation history (``n_obs_steps = 2``): same encoder, same
head, and ``warmup_steps + finetune_steps`` head steps (the same budget as CAMP's head training).

Inference. Each call to ``predict`` is one env step. The memory advances one step with the
previous step's input ``(f(o_{t-1}), p_{t-1}, a_{t-1})`` (the start token at ``t = 0``) - O(1),
whatever the episode length. When a row's action queue is empty, DDIM samples a chunk of
``horizon`` actions from ``c_t`` and the queue takes its first ``n_action_steps``; the action
returned is the queue's head. The state the caller carries holds the LSTM state, the pending
memory input, the observation history (DP), the queue and the step counter, per row, as numpy
arrays; rows never mix. ``episode_start[i]`` resets row ``i``.

Randomness at inference. ``deterministic=True`` draws each chunk's initial noise from a
generator seeded by ``(seed, t, noise_key)`` of that row: the same observations give the same
actions, in a batch or alone, before and after save/load. ``state["noise_key"]`` (0 unless set)
tells episodes apart: with one key for all, every episode would draw the same noise at the same
step and so make the same choice wherever the demonstrations were multimodal (which goal
first). :meth:`RolloutPolicy.reset` takes the episode seed as the key, and the evaluator passes
it. ``deterministic=False`` draws from the estimator's own generator (seeded by ``seed`` at
fit/load), so rollouts differ.
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import inspect
import json
import platform
import warnings
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from camp.memory import TARGETS
from camp.network import PolicyNetwork
from camp.normalize import Normalizer
from camp.presets import PRESETS, resolve
from camp.train_state import TrainState, fingerprint
from camp.training import (SCHEDULES, MetricLogger, Trainer, build_flat_data,
                           default_memory_image_keys, episode_obs, infer_obs_spec)

FORMAT_NAME = "camp-policy"
FORMAT_VERSION = 1


class NotFittedError(ValueError, AttributeError):
    """The estimator is used before ``fit`` (or ``load``)."""


def resolve_device(device: str | torch.device) -> torch.device:
    """``"auto"``: CUDA when present, else CPU; anything else is passed to ``torch.device``."""
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def run_name(task: str | None, method: str, seed: int) -> str:
    """Run folder name ``{task}__{method}__{seed}__{time}`` (``/`` in task ids becomes ``_``)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return f"{(task or 'task').replace('/', '_')}__{method}__{seed}__{stamp}"


def _jsonable(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def _seed_for(seed: int, t: int, key: int = 0) -> int:
    entropy = [int(seed) & 0xFFFFFFFF, int(t)] + ([int(key) & 0xFFFFFFFF] if key else [])
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0] % (2 ** 63 - 1))


class CAMP:
    """Compressed Action Memory Policy (see ``spec/method.md``).

    Parameters
    ----------
    preset
        ``"smoke"``, ``"cpu"`` or ``"paper"``: the defaults of every parameter left at None.
    seed
        Seeds initialisation, data order, training noise and inference noise.
    device
        ``"auto"`` (CUDA when present, else CPU), ``"cpu"``, ``"cuda"``, ...
    verbose
        Progress bars and a summary; False for CI.
    use_memory
        CAMP: True. False gives the memoryless Diffusion Policy.
    n_obs_steps
        Observation steps the head sees (CAMP 1, DP 2).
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
    lowdim_encoder, lowdim_feature_dim
        ``"identity"`` or ``"mlp"`` for the state/proprioception path, and the MLP's width.
    image_feature_dim, encoder_width, num_keypoints, image_crop
        Image encoder: output size, first-stage channels (64 = ResNet-18), spatial-softmax
        keypoints, crop fraction (random in training, central at inference; 1 = none).
    memory_image_keys
        Cameras the memory sees; None = every camera that is not a wrist view.
    obs_keys
        Observation parts used; None = all parts in the dataset.
    horizon, n_action_steps
        Chunk length ``H`` and how many of its actions are executed before resampling.
    down_dims, step_embed_dim, kernel_size, n_groups
        U-Net size.
    num_train_timesteps, num_inference_steps
        DDPM and DDIM steps.
    schedule
        ``"staged"``, ``"joint"``, ``"freeze"`` or ``"finetune"`` (see :mod:`camp.training`).
    pretrain_steps, warmup_steps, finetune_steps
        Step budgets of memory pretraining, frozen warm-up (``N_warm``) and finetuning.
    pretrain_lr, lr, weight_decay, alpha
        AdamW learning rates (memory pretraining, head training), weight decay, LSTM lr scale.
    memory_batch_size, batch_size
        Episodes per memory step; samples per head step.
    lr_warmup_steps, ema_power, log_every
        Cosine warm-up steps, EMA power, metric interval.
    """

    _method = "camp"
    _default_use_memory = True
    _default_n_obs_steps = 1

    def __init__(self, preset: str = "cpu", seed: int = 0, device: str = "auto",
                 verbose: bool = True, use_memory: bool | None = None,
                 n_obs_steps: int | None = None, hidden_dim: int | None = None,
                 num_layers: int | None = None, recon_target: str | None = None,
                 num_coefficients: int | None = None, memory_window: int | None = None,
                 gamma: float | None = None, lambda_cons: float | None = None,
                 cons_offsets: tuple | None = None, vq: bool | None = None,
                 codebook_size: int | None = None, commitment: float | None = None,
                 code_dim: int | None = None, code_norm: bool | None = None,
                 lowdim_encoder: str | None = None,
                 lowdim_feature_dim: int | None = None, image_feature_dim: int | None = None,
                 encoder_width: int | None = None, num_keypoints: int | None = None,
                 image_crop: float | None = None, memory_image_keys: list | None = None,
                 obs_keys: list | None = None, horizon: int | None = None,
                 n_action_steps: int | None = None, down_dims: tuple | None = None,
                 step_embed_dim: int | None = None, kernel_size: int | None = None,
                 n_groups: int | None = None, num_train_timesteps: int | None = None,
                 num_inference_steps: int | None = None, schedule: str | None = None,
                 pretrain_steps: int | None = None, warmup_steps: int | None = None,
                 finetune_steps: int | None = None, pretrain_lr: float | None = None,
                 lr: float | None = None, weight_decay: float | None = None,
                 alpha: float | None = None, memory_batch_size: int | None = None,
                 batch_size: int | None = None, lr_warmup_steps: int | None = None,
                 ema_power: float | None = None, log_every: int | None = None) -> None:
        self.preset = preset
        self.seed = seed
        self.device = device
        self.verbose = verbose
        self.use_memory = use_memory
        self.n_obs_steps = n_obs_steps
        self.hidden_dim = hidden_dim
        self.num_layers = num_layers
        self.recon_target = recon_target
        self.num_coefficients = num_coefficients
        self.memory_window = memory_window
        self.gamma = gamma
        self.lambda_cons = lambda_cons
        self.cons_offsets = cons_offsets
        self.vq = vq
        self.codebook_size = codebook_size
        self.commitment = commitment
        self.code_dim = code_dim
        self.code_norm = code_norm
        self.lowdim_encoder = lowdim_encoder
        self.lowdim_feature_dim = lowdim_feature_dim
        self.image_feature_dim = image_feature_dim
        self.encoder_width = encoder_width
        self.num_keypoints = num_keypoints
        self.image_crop = image_crop
        self.memory_image_keys = memory_image_keys
        self.obs_keys = obs_keys
        self.horizon = horizon
        self.n_action_steps = n_action_steps
        self.down_dims = down_dims
        self.step_embed_dim = step_embed_dim
        self.kernel_size = kernel_size
        self.n_groups = n_groups
        self.num_train_timesteps = num_train_timesteps
        self.num_inference_steps = num_inference_steps
        self.schedule = schedule
        self.pretrain_steps = pretrain_steps
        self.warmup_steps = warmup_steps
        self.finetune_steps = finetune_steps
        self.pretrain_lr = pretrain_lr
        self.lr = lr
        self.weight_decay = weight_decay
        self.alpha = alpha
        self.memory_batch_size = memory_batch_size
        self.batch_size = batch_size
        self.lr_warmup_steps = lr_warmup_steps
        self.ema_power = ema_power
        self.log_every = log_every

    # --- scikit-learn protocol ------------------------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor parameters (as given: None means "from the preset")."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> "CAMP":
        """Set constructor parameters; unknown names raise ``ValueError``."""
        names = set(self._param_names())
        for key, value in params.items():
            if key not in names:
                raise ValueError(f"{type(self).__name__} has no parameter {key!r}; "
                                 f"valid: {sorted(names)}")
            setattr(self, key, value)
        return self

    def __repr__(self) -> str:
        given = {k: v for k, v in self.get_params().items()
                 if v is not None and k not in ("preset", "seed")}
        extra = "".join(f", {k}={v!r}" for k, v in given.items()
                        if not (k == "device" and v == "auto") and not (k == "verbose" and v))
        return f"{type(self).__name__}(preset={self.preset!r}, seed={self.seed!r}{extra})"

    def _check_fitted(self) -> None:
        if not hasattr(self, "model_"):
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet: call "
                                 f"fit(dataset) or {type(self).__name__}.load(path) first")

    # --- configuration ---------------------------------------------------------------------------
    def _resolved_config(self) -> dict[str, Any]:
        over = {k: v for k, v in self.get_params().items()
                if k not in ("preset", "seed", "device", "verbose", "use_memory", "n_obs_steps",
                             "obs_keys")}
        cfg = resolve(self.preset, over)
        cfg["use_memory"] = self._default_use_memory if self.use_memory is None else bool(
            self.use_memory)
        cfg["n_obs_steps"] = int(self._default_n_obs_steps if self.n_obs_steps is None
                                 else self.n_obs_steps)
        cfg["obs_keys"] = None if self.obs_keys is None else list(self.obs_keys)
        cfg["down_dims"] = [int(d) for d in cfg["down_dims"]]
        cfg["cons_offsets"] = [int(n) for n in cfg["cons_offsets"]]
        if cfg["schedule"] not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {cfg['schedule']!r}")
        if cfg["recon_target"] not in TARGETS:
            raise ValueError(f"recon_target must be one of {TARGETS}, got {cfg['recon_target']!r}")
        if not 1 <= cfg["n_action_steps"] <= cfg["horizon"]:
            raise ValueError(f"n_action_steps must be in [1, horizon={cfg['horizon']}], got "
                             f"{cfg['n_action_steps']}")
        if cfg["n_obs_steps"] < 1:
            raise ValueError(f"n_obs_steps must be >= 1, got {cfg['n_obs_steps']}")
        for k in ("pretrain_steps", "warmup_steps", "finetune_steps"):
            if int(cfg[k]) < 0:
                raise ValueError(f"{k} must be >= 0, got {cfg[k]}")
        if cfg["warmup_steps"] + cfg["finetune_steps"] < 1:
            raise ValueError("warmup_steps + finetune_steps must be >= 1 (the head must train)")
        return cfg

    @staticmethod
    def _load_dataset(dataset: Any) -> Any:
        if isinstance(dataset, (str, Path)):
            from camp.data import load_dataset

            return load_dataset(dataset)
        if isinstance(dataset, (list, tuple)):
            from camp.data import Dataset

            return Dataset(list(dataset))
        if not hasattr(dataset, "episodes"):
            raise TypeError(f"fit needs a dataset path, a camp.data.Dataset or a list of episodes, "
                            f"got {type(dataset).__name__}")
        return dataset

    def _data_spec(self, dataset: Any, cfg: dict[str, Any]) -> dict[str, Any]:
        episodes = [ep for ep in dataset.episodes if len(ep.actions) > 0]
        if not episodes:
            raise ValueError("the dataset holds no episode with actions")
        obs0 = episode_obs(episodes[0])
        keys = cfg["obs_keys"] if cfg["obs_keys"] is not None else list(obs0)
        missing = [k for k in keys if k not in obs0]
        if missing:
            raise ValueError(f"obs_keys {missing} are not in the dataset; it has {sorted(obs0)}")
        obs_spec = infer_obs_spec({k: obs0[k] for k in keys})
        act_dim = int(np.asarray(episodes[0].actions).shape[1])
        for i, ep in enumerate(episodes):
            obs = episode_obs(ep)
            if np.asarray(ep.actions).shape[1] != act_dim:
                raise ValueError(f"episode {i} has action dim {np.asarray(ep.actions).shape[1]}, "
                                 f"episode 0 has {act_dim}")
            for k in keys:
                if k not in obs or tuple(np.asarray(obs[k]).shape[1:]) != tuple(
                        np.asarray(obs0[k]).shape[1:]):
                    raise ValueError(f"episode {i}: observation '{k}' is missing or has another "
                                     f"shape than in episode 0 ({np.asarray(obs0[k]).shape[1:]})")
        image_keys = [k for k in keys if obs_spec[k]["kind"] == "image"]
        lowdim_keys = [k for k in keys if obs_spec[k]["kind"] == "lowdim"]
        mem_keys = (list(cfg["memory_image_keys"]) if cfg["memory_image_keys"] is not None
                    else default_memory_image_keys(image_keys))
        bad = [k for k in mem_keys if k not in image_keys]
        if bad:
            raise ValueError(f"memory_image_keys {bad} are not camera parts; cameras: {image_keys}")
        image_shapes = {}
        for k in image_keys:
            s = obs_spec[k]["shape"]
            image_shapes[k] = list(s[2:] + s[:2]) if obs_spec[k]["layout"] == "hwc" else list(s)
        lengths = [len(ep.actions) for ep in episodes]
        window = int(cfg["memory_window"] or max(lengths))
        return {"obs": obs_spec, "obs_keys": keys, "lowdim_keys": lowdim_keys,
                "image_keys": image_keys, "memory_image_keys": mem_keys,
                "image_shapes": image_shapes, "action_dim": act_dim, "window": window,
                "lowdim_dim": int(sum(int(np.prod(obs_spec[k]["shape"])) for k in lowdim_keys)),
                "max_episode_length": int(max(lengths)), "n_episodes": len(episodes),
                "n_steps": int(sum(lengths))}

    def _build_network(self, cfg: dict, spec: dict, device: torch.device) -> PolicyNetwork:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(self.seed))
            net = PolicyNetwork(cfg, spec)
        return net.to(device)

    # --- fit -----------------------------------------------------------------------------------
    def fit(self, dataset: Any, run_dir: str | Path | None = None,
            save_every_minutes: float = 5.0) -> "CAMP":
        """Train on demonstrations.

        Parameters
        ----------
        dataset
            A dataset path (``.h5`` or DP ``.zarr``), a :class:`camp.data.Dataset`, or a list of
            :class:`camp.data.Episode`.
        run_dir
            Run folder for ``config.json``, ``metrics.jsonl`` and the final ``checkpoint/``;
            nothing is written when None. While training it holds ``train_state.pt``, saved
            every ``save_every_minutes`` and on Ctrl-C / SIGTERM: a fit into a run folder that
            holds one, with the same setting and data, resumes from it
            (:mod:`camp.train_state`).
        save_every_minutes
            Minutes between saves of the training state (with a ``run_dir``).

        Returns
        -------
        self
        """
        cfg = self._resolved_config()
        device = resolve_device(self.device)
        ds = self._load_dataset(dataset)
        spec = self._data_spec(ds, cfg)
        episodes = [ep for ep in ds.episodes if len(ep.actions) > 0]
        # normalization over all steps (executed and, where noise was injected, expert actions)
        arrays = {"action": np.concatenate(
            [np.asarray(a, np.float32) for ep in episodes
             for a in (ep.actions, ep.expert_actions) if a is not None])}
        for k in spec["lowdim_keys"]:
            arrays[k] = np.concatenate([episode_obs(ep)[k].reshape(len(ep.actions), -1)
                                        for ep in episodes]).astype(np.float32)
        normalizer = Normalizer.fit(arrays)
        target_dims = normalizer.varying("action").tolist() or [0]
        spec["target_dims"] = [int(d) for d in target_dims]
        spec["env_id"] = getattr(ds, "env_id", None)
        spec["env_kwargs"] = _jsonable(getattr(ds, "env_kwargs", {}) or {})

        net = self._build_network(cfg, spec, device)
        data = build_flat_data(episodes, spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                               normalizer, cfg["horizon"], cfg["n_obs_steps"], net, device)
        rdir = Path(run_dir) if run_dir is not None else None
        state = None
        if rdir is not None:  # before anything is written there: a refused state loses nothing
            state = TrainState(rdir, fingerprint(self._method, int(self.seed), _jsonable(cfg),
                                                 _jsonable(spec), data.actions),
                               every_s=60.0 * float(save_every_minutes))
            state.load()
        history: list[dict] = []
        logger = MetricLogger(rdir, history)
        if rdir is not None:
            (rdir / "config.json").write_text(json.dumps(_jsonable(
                {"class": type(self).__name__, "method": self._method,
                 "params": self.get_params(), "config": cfg, "spec": spec}), indent=2))
        trainer = Trainer(net, data, cfg, int(self.seed), logger, bool(self.verbose), state)
        head_steps = int(cfg["warmup_steps"]) + int(cfg["finetune_steps"])
        with state if state is not None else contextlib.nullcontext(), \
                contextlib.closing(logger):
            if cfg["use_memory"]:
                sched = cfg["schedule"]
                if sched != "joint" and cfg["pretrain_steps"] > 0:
                    trainer.pretrain(int(cfg["pretrain_steps"]))
                frozen = {"staged": int(cfg["warmup_steps"]), "joint": 0,
                          "freeze": head_steps, "finetune": 0}[sched]
                scale = 1.0 if sched == "joint" else float(cfg["alpha"])
                ema = trainer.train_head(head_steps, frozen, scale, sched)
            else:
                ema = trainer.train_head(head_steps, 0, 1.0, "dp")
            raw_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            ema.copy_to(net.parameters())
            summary = dict(trainer.summary)
            if cfg["use_memory"]:
                summary["rec_loss_after_training"] = trainer.dataset_rec_loss()
            logger.log("summary", head_steps, {f"summary/{k}": v for k, v in summary.items()})
        net.eval()
        self.model_ = net
        self.raw_state_ = raw_state
        self.normalizer_ = normalizer
        self.config_ = cfg
        self.spec_ = spec
        self.history_ = {"metrics": history, "summary": summary}
        self.device_ = device
        self._init_inference()
        if self.verbose and cfg["use_memory"]:
            before = summary.get("rec_loss_before_finetune", summary.get("pretrain_final_loss_rec"))
            print(f"[camp] reconstruction loss before finetuning: "
                  f"{before if before is None else round(before, 4)}, after: "
                  f"{summary['rec_loss_after_training']:.4f}")
        if rdir is not None:
            self.save(rdir / "checkpoint")
            self.run_dir_ = rdir
            state.remove()
            if state.stop_requested:  # asked to stop after the last step: the fit is saved
                raise KeyboardInterrupt(f"stopped as asked; the finished fit is in "
                                        f"{rdir / 'checkpoint'}")
        return self

    # --- inference -------------------------------------------------------------------------------
    def _init_inference(self) -> None:
        self._noise_gen = torch.Generator().manual_seed(int(self.seed) + 1)
        self._fast_head = None  # traced on first use (after fit/load the weights are final)

    def _head_forward(self):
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

    def _obs_tensors(self, obs: Any) -> tuple[torch.Tensor, dict[str, torch.Tensor], int, bool]:
        spec = self.spec_
        keys = spec["obs_keys"]
        if not isinstance(obs, Mapping):
            if len(keys) != 1:
                raise ValueError(f"this policy takes a dict observation with parts {keys}, got "
                                 f"an array")
            obs = {keys[0]: obs}
        missing = [k for k in keys if k not in obs]
        if missing:
            raise ValueError(f"observation lacks parts {missing}; the policy was trained on "
                             f"{keys} (dataset {spec.get('env_id')})")
        batched, n = None, None
        arrays = {}
        for k in keys:
            arr = np.asarray(obs[k])
            want = tuple(spec["obs"][k]["shape"])
            if spec["obs"][k]["kind"] == "lowdim" and arr.ndim == 0:
                arr = arr.reshape(1)
            if tuple(arr.shape) == want:
                b, rows = False, 1
                arr = arr[None]
            elif tuple(arr.shape[1:]) == want:
                b, rows = True, arr.shape[0]
            else:
                raise ValueError(
                    f"observation '{k}' has shape {arr.shape}; expected {want} per step or "
                    f"(N, {', '.join(map(str, want))}) batched, as in the training dataset "
                    f"({spec.get('env_id')})")
            if batched is not None and (b != batched or rows != n):
                raise ValueError(f"observation parts disagree on batching: '{k}' has shape "
                                 f"{np.asarray(obs[k]).shape}")
            batched, n = b, rows
            arrays[k] = arr
        dev = self.device_
        parts = [self.normalizer_.normalize(k, arrays[k].reshape(n, -1).astype(np.float32))
                 for k in spec["lowdim_keys"]]
        low = torch.as_tensor(np.concatenate(parts, axis=1) if parts
                              else np.zeros((n, 0), np.float32), device=dev)
        images = {}
        for k in spec["image_keys"]:
            a = arrays[k]
            if spec["obs"][k]["layout"] == "hwc":
                a = np.moveaxis(a, -1, 1)
            images[k] = torch.as_tensor(np.ascontiguousarray(a), device=dev)
        return low, images, n, bool(batched)

    def initial_state(self, n: int = 1) -> dict[str, np.ndarray]:
        """A fresh state for ``n`` rows (what ``predict(state=None)`` starts from)."""
        self._check_fitted()
        net, cfg = self.model_, self.config_
        a = self.spec_["action_dim"]
        state = {"t": np.zeros(n, np.int64), "queue": np.zeros((n, cfg["n_action_steps"], a),
                                                               np.float32),
                 "queue_len": np.zeros(n, np.int64), "noise_key": np.zeros(n, np.int64)}
        if net.use_memory:
            shape = (n, cfg["num_layers"], cfg["hidden_dim"])
            state["h"] = np.zeros(shape, np.float32)
            state["c"] = np.zeros(shape, np.float32)
            state["pending"] = np.zeros((n, net.memory.start_token.shape[0]), np.float32)
        if cfg["n_obs_steps"] > 1:
            state["obs_hist"] = np.zeros((n, cfg["n_obs_steps"] - 1, net.obs_feature_dim),
                                         np.float32)
        return state

    def _noise(self, rows: np.ndarray, t: np.ndarray, keys: np.ndarray,
               deterministic: bool) -> torch.Tensor:
        shape = (self.config_["horizon"], self.spec_["action_dim"])
        if deterministic:
            out = [torch.randn(shape, generator=torch.Generator().manual_seed(
                _seed_for(self.seed, int(t[r]), int(keys[r])))) for r in rows]
            noise = torch.stack(out)
        else:
            noise = torch.randn((len(rows),) + shape, generator=self._noise_gen)
        return noise.to(self.device_)

    def predict(self, obs: Any, state: dict[str, np.ndarray] | None = None,
                episode_start: Any = None, deterministic: bool = True
                ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The action for this step, and the state to pass to the next call.

        Parameters
        ----------
        obs
            Raw observation as the env gives it: a dict of parts (or an array for a single-part
            policy), unbatched or with a leading batch dimension ``N``.
        state
            What the previous call returned; None starts every row fresh.
        episode_start
            ``(N,)`` bools: rows whose episode starts at this observation (memory, history and
            queue are reset). Ignored rows continue.
        deterministic
            Seeded initial noise (see the module docstring) when True.

        Returns
        -------
        action, state
            Raw action ``(A,)`` or ``(N, A)``, and the new state (a dict of numpy arrays).
        """
        return self._advance(obs, state, episode_start, deterministic, None)

    def observe(self, obs: Any, action: Any, state: dict[str, np.ndarray] | None = None,
                episode_start: Any = None) -> dict[str, np.ndarray]:
        """The state after ``action`` was executed at ``obs``, whoever chose it.

        For steps the policy did not drive (a demonstration prefix, a human takeover, a safety
        override): the memory and observation history advance with the executed action, as in
        training, and no chunk is sampled; the action queue is emptied, so the next
        :meth:`predict` plans afresh. ``action`` is raw, ``(A,)`` or ``(N, A)`` like the
        observation.
        """
        return self._advance(obs, state, episode_start, True, action)[1]

    def _advance(self, obs: Any, state: dict[str, np.ndarray] | None, episode_start: Any,
                 deterministic: bool, executed: Any
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """One step of :meth:`predict` (``executed`` None) or :meth:`observe`."""
        self._check_fitted()
        net, cfg = self.model_, self.config_
        low, images, n, batched = self._obs_tensors(obs)
        if state is None:
            state = self.initial_state(n)
            start = np.ones(n, bool)
        else:
            if len(state["t"]) != n:
                raise ValueError(f"state holds {len(state['t'])} rows, the observation {n}")
            state = {k: v.copy() for k, v in state.items()}
            start = (np.zeros(n, bool) if episode_start is None
                     else np.broadcast_to(np.asarray(episode_start, bool).reshape(-1), (n,)))
        fresh = self.initial_state(n)
        for k in state:
            if k != "noise_key":  # the caller's key survives an episode start
                state[k][start] = fresh[k][start]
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
            code = None
            if net.use_memory:
                first = torch.as_tensor(t == 0, device=dev)[:, None]
                pending = torch.as_tensor(state["pending"], device=dev)
                x = torch.where(first, net.memory.start_token[None].expand_as(pending), pending)
                hc = (torch.as_tensor(state["h"], device=dev).transpose(0, 1).contiguous(),
                      torch.as_tensor(state["c"], device=dev).transpose(0, 1).contiguous())
                h, (hh, cc) = net.memory.step(x, hc)
                state["h"] = hh.transpose(0, 1).cpu().numpy()
                state["c"] = cc.transpose(0, 1).cpu().numpy()
                code, _, _ = net.memory_code(h)
            if executed is not None:
                action = np.asarray(executed, np.float32).reshape(n, -1)
                if action.shape[1] != self.spec_["action_dim"]:
                    raise ValueError(f"action has {action.shape[1]} values per row; this policy "
                                     f"acts with {self.spec_['action_dim']}")
                state["queue_len"][:] = 0  # the plan is stale once someone else acted
                need = np.zeros(0, np.int64)
            else:
                need = np.nonzero(state["queue_len"] == 0)[0]
            if len(need):
                rows = torch.as_tensor(need, device=dev)
                cond = net.condition(hist[rows], None if code is None else code[rows])
                noise = self._noise(need, t, state["noise_key"], deterministic)
                chunk = net.head.sample(cond, noise, self._head_forward())
                raw = self.normalizer_.unnormalize("action", chunk).cpu().numpy()
                state["queue"][need] = raw[:, : cfg["n_action_steps"]]
                state["queue_len"][need] = cfg["n_action_steps"]
            if executed is None:
                action = state["queue"][:, 0].copy()
                state["queue"] = np.roll(state["queue"], -1, axis=1)
                state["queue_len"] = state["queue_len"] - 1
            if net.use_memory:
                a_norm = self.normalizer_.normalize("action", torch.as_tensor(action, device=dev))
                state["pending"] = net.memory_input(enc, a_norm).cpu().numpy()
        state["t"] = t + 1
        return (action if batched else action[0]), state

    def as_policy(self, deterministic: bool = True) -> "RolloutPolicy":
        """A stateful policy for rollout loops: ``reset()`` between episodes, ``act(obs)``."""
        self._check_fitted()
        return RolloutPolicy(self, deterministic)

    # --- persistence -----------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the fitted estimator to a folder (``config.json``, ``model.safetensors`` with the
        EMA/inference weights, ``model_raw.safetensors``, ``normalizer.json``, ``meta.json``,
        ``history.json``)."""
        from safetensors.torch import save_file

        self._check_fitted()
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        config = {"class": type(self).__name__, "method": self._method,
                  "params": self.get_params(), "config": self.config_, "spec": self.spec_}
        (path / "config.json").write_text(json.dumps(_jsonable(config), indent=2))
        save_file({k: v.detach().cpu().contiguous() for k, v in self.model_.state_dict().items()},
                  str(path / "model.safetensors"))
        save_file({k: v.detach().cpu().contiguous() for k, v in self.raw_state_.items()},
                  str(path / "model_raw.safetensors"))
        (path / "normalizer.json").write_text(json.dumps(self.normalizer_.to_dict(), indent=2))
        (path / "history.json").write_text(json.dumps(_jsonable(self.history_)))
        import camp
        import diffusers
        import safetensors

        meta = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                "camp": camp.__version__, "torch": torch.__version__,
                "diffusers": diffusers.__version__, "safetensors": safetensors.__version__,
                "numpy": np.__version__, "python": platform.python_version(),
                "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        (path / "meta.json").write_text(json.dumps(meta, indent=2))
        return path

    @classmethod
    def load(cls, path: str | Path, device: str | None = None) -> "CAMP":
        """Load a folder written by :meth:`save` (the class recorded there is returned, so
        ``CAMP.load`` also loads a ``DiffusionPolicy``).

        Parameters
        ----------
        path
            The folder.
        device
            Overrides the saved ``device`` parameter (e.g. ``"cpu"`` for a GPU-trained model).
        """
        from safetensors.torch import load_file

        path = Path(path)
        meta_path = path / "meta.json"
        if not meta_path.exists():
            raise FileNotFoundError(f"{path} is not a saved policy (no meta.json); save one with "
                                    f"est.save(path) or train with `camp-cli train`")
        meta = json.loads(meta_path.read_text())
        if meta.get("format") != FORMAT_NAME or meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"{path} is a {meta.get('format')} checkpoint of format version "
                f"{meta.get('format_version')}, this camp ({_camp_version()}) reads {FORMAT_NAME} "
                f"version {FORMAT_VERSION}: retrain it, or load it with camp "
                f"{meta.get('camp', '?')}, which wrote it")
        config = json.loads((path / "config.json").read_text())
        klass = _CLASSES.get(config["class"])
        if klass is None:
            raise ValueError(f"{path}: unknown estimator class {config['class']!r}")
        params = dict(config["params"])
        for k in ("down_dims", "cons_offsets"):
            if params.get(k) is not None:
                params[k] = tuple(params[k])
        if device is not None:
            params["device"] = device
        est = klass(**params)
        cfg, spec = config["config"], config["spec"]
        for k in spec["obs"]:
            spec["obs"][k]["shape"] = tuple(spec["obs"][k]["shape"])
        dev = resolve_device(est.device)
        net = est._build_network(cfg, spec, dev)
        state = load_file(str(path / "model.safetensors"), device=str(dev))
        net.load_state_dict(state)
        net.eval()
        raw_path = path / "model_raw.safetensors"
        est.model_ = net
        est.raw_state_ = load_file(str(raw_path)) if raw_path.exists() else dict(state)
        est.normalizer_ = Normalizer.from_dict(json.loads((path / "normalizer.json").read_text()))
        est.config_, est.spec_, est.device_ = cfg, spec, dev
        hist_path = path / "history.json"
        est.history_ = json.loads(hist_path.read_text()) if hist_path.exists() else {}
        est._init_inference()
        return est

    def __getstate__(self) -> dict:
        # the inference generator is not picklable on every torch; recreate it on unpickle
        d = dict(self.__dict__)
        d.pop("_noise_gen", None)
        d.pop("_fast_head", None)
        return d

    def __setstate__(self, d: dict) -> None:
        self.__dict__.update(d)
        if hasattr(self, "model_"):
            self._init_inference()


class DiffusionPolicy(CAMP):
    """The memoryless Diffusion Policy baseline (Chi et al.): CAMP's encoder and head, no memory,
    two observation steps. Memory parameters are accepted and ignored; the head trains for
    ``warmup_steps + finetune_steps`` steps."""

    _method = "dp"
    _default_use_memory = False
    _default_n_obs_steps = 2


_CLASSES = {"CAMP": CAMP, "DiffusionPolicy": DiffusionPolicy}


def _camp_version() -> str:
    import camp

    return camp.__version__


def load(path: str | Path, device: str | None = None) -> CAMP:
    """Load any estimator saved by :meth:`CAMP.save` (CAMP or DiffusionPolicy)."""
    return CAMP.load(path, device=device)


class RolloutPolicy:
    """Stateful wrapper for rollout loops: holds the memory state and the action queue.

    Raw env observations in, raw actions out; call :meth:`reset` at every episode start (the
    evaluator does). Batched observations work as in :meth:`CAMP.predict`.
    """

    def __init__(self, estimator: CAMP, deterministic: bool = True) -> None:
        self.estimator = estimator
        self.deterministic = deterministic
        self.state: dict[str, np.ndarray] | None = None
        self._key = 0

    def reset(self, seed: int | None = None) -> None:
        """Forget everything: the next ``act`` starts a fresh episode. ``seed`` (the episode's,
        say) keys the deterministic noise, so that episodes do not all draw the same."""
        self.state = None
        self._key = 0 if seed is None else int(seed)

    def _episode_state(self) -> dict[str, np.ndarray] | None:
        """The state to step from: at an episode's first step, a fresh one keyed by the seed
        (None, a fresh unkeyed state, when reset had no seed)."""
        if self.state is None and self._key:
            self.state = self.estimator.initial_state(1)
            self.state["noise_key"][:] = self._key
        return self.state

    def act(self, obs: Any) -> np.ndarray:
        """The action for this observation."""
        action, self.state = self.estimator.predict(obs, self._episode_state(), None,
                                                    self.deterministic)
        return action

    def observe(self, obs: Any, action: Any) -> None:
        """Record a step someone else drove (see :meth:`CAMP.observe`); the next ``act``
        replans from there."""
        self.state = self.estimator.observe(obs, action, self._episode_state())
