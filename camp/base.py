"""The estimator base every policy shares: parameters, fit, the recurrent predict API, save/load.

Conventions (``spec/conventions.md``): scikit-learn's estimator contract (``__init__`` stores its
keyword arguments and nothing else; ``fit(dataset) -> self``; fitted attributes end in ``_``;
``get_params`` / ``set_params``; :class:`NotFittedError` before ``fit``) and Stable-Baselines3's
recurrent ``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``.

A policy is a dataclass of its hyperparameters (the dataclass writes the ``__init__`` that only
stores them, and a policy that adds parameters to another's declares only the new ones). Every
hyperparameter defaults to ``None``, meaning "the preset's value" (each policy's
``configuration`` module); an explicit value overrides the preset.

What a policy adds to :class:`BasePolicy`:

* ``_presets`` (its ``smoke`` / ``cpu`` / ``paper`` tables) and ``_configure(cfg)``: the resolved
  configuration's class defaults and validation;
* ``_network_class``: its torch module (built from ``cfg, spec``); ``_trainer`` (a
  :class:`camp.training.Trainer`) and ``_train(trainer)``: its training stages;
* ``initial_state(n)`` and ``_advance(obs, state, episode_start, deterministic, executed)``: one
  env step of :meth:`BasePolicy.predict` (``executed`` None) or :meth:`BasePolicy.observe`.

The state the caller carries is a dict of numpy arrays with one row per env: rows never mix, and
``episode_start[i]`` resets row ``i``.

Checkpoints (:meth:`BasePolicy.save`) are folders with ``config.json`` (class, method name,
parameters, resolved configuration, data spec), ``model.safetensors`` (inference weights),
``model_raw.safetensors`` (training weights, where they differ), ``normalizer.json``,
``history.json`` and ``meta.json`` (format and package versions). :func:`load` reads the class
name recorded there and hands the folder to that class (:mod:`camp.policies` maps names to
classes). Format versions: 2 since DP's checkpoints hold only DP's parts and configuration (v1
DP checkpoints held CAMP's memory settings and its ``target_dims`` buffer); v1 still loads.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime as _dt
import inspect
import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from camp.data.flat import (build_flat_data, dataset_spec, fit_normalizer, relative_obs_affine,
                             relative_reference)
from camp.data.normalize import Normalizer
from camp.train_state import TrainState, fingerprint
from camp.training import MetricLogger, Trainer

FORMAT_NAME = "camp-policy"
FORMAT_VERSION = 2
#: Versions :func:`load` reads (see the module docstring for what changed).
READABLE_VERSIONS = (1, 2)


class NotFittedError(ValueError, AttributeError):
    """The estimator is used before ``fit`` (or ``load``)."""


def resolve_device(device: str | torch.device) -> torch.device:
    """``"auto"``: CUDA when present, else CPU; anything else is passed to ``torch.device``.
    Under torchrun, ``cuda`` is this process's GPU (``cuda:LOCAL_RANK``)."""
    from camp.distributed import local_device

    if str(device) == "auto":
        return local_device(torch.device("cuda" if torch.cuda.is_available() else "cpu"))
    return local_device(torch.device(device))


def resolve(presets: Mapping[str, dict[str, Any]], preset: str, overrides: dict[str, Any]
            ) -> dict[str, Any]:
    """The preset's values, updated with the overrides that are not None."""
    if preset not in presets:
        raise ValueError(f"unknown preset {preset!r}; choose from {sorted(presets)}")
    cfg = dict(presets[preset])
    unknown = set(overrides) - set(cfg)
    if unknown:
        raise ValueError(f"unknown hyperparameters {sorted(unknown)}")
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    return cfg


def jsonable(x: Any) -> Any:
    """``x`` with numpy scalars and arrays, tuples and non-string keys made JSON-safe."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


@dataclass(eq=False, repr=False)
class BasePolicy:
    """What every policy shares (see the module docstring).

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
    obs_keys
        Observation parts used; None = all parts in the dataset.
    """

    preset: str = "cpu"
    seed: int = 0
    device: str = "auto"
    verbose: bool = True
    obs_keys: list | None = None

    # Class settings (not annotated, so not dataclass fields):
    # the method name recorded in checkpoints and run folders
    _method = ""
    # preset name -> every hyperparameter that resolves from a preset
    _presets = {}
    # settings added after checkpoints had been saved without them, with the value those
    # checkpoints were trained with; filled in on load and when a bench compares settings
    _legacy_defaults = {}
    # parameters the class resolves itself in ``_configure`` (not from the presets)
    _special = ()
    # parameters accepted and not used (so that one setting applies to several methods)
    _ignored = ()
    # attributes rebuilt by ``_init_inference`` instead of pickled
    _transient = ()
    # state entries an episode start keeps (the caller's noise key)
    _kept_on_reset = ()
    # the class of the policy's network (built from ``cfg, spec``) and of its trainer
    _network_class = None
    _trainer = Trainer

    # --- scikit-learn protocol ------------------------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor parameters (as given: None means "from the preset")."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> "BasePolicy":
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
        skip = {"preset", "seed", "device", "verbose", "obs_keys", *self._special,
                *self._ignored}
        cfg = resolve(self._presets, self.preset,
                      {k: v for k, v in self.get_params().items() if k not in skip})
        cfg["obs_keys"] = None if self.obs_keys is None else list(self.obs_keys)
        self._configure(cfg)
        return cfg

    def _configure(self, cfg: dict[str, Any]) -> None:
        """Fill the class-resolved entries of ``cfg`` and validate it (raise ``ValueError``)."""

    # --- fit -----------------------------------------------------------------------------------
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
        """What the data look like (:func:`camp.data.flat.dataset_spec`); a policy adds what its
        network needs to know of them."""
        episodes = [ep for ep in dataset.episodes if len(ep.actions) > 0]
        if not episodes:
            raise ValueError("the dataset holds no episode with actions")
        return dataset_spec(episodes, cfg["obs_keys"])

    def _network(self, cfg: dict[str, Any], spec: dict[str, Any]) -> torch.nn.Module:
        """A fresh network for the configuration and the data spec."""
        return self._network_class(cfg, spec)

    def _build_network(self, cfg: dict, spec: dict, device: torch.device) -> torch.nn.Module:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(self.seed))
            net = self._network(cfg, spec)
        return net.to(device)

    def _train(self, trainer: Trainer) -> tuple[dict[str, torch.Tensor], dict[str, float], int]:
        """Run the training stages with ``trainer`` (an instance of the class's ``_trainer``);
        leave the inference weights in ``trainer.net``.

        Returns
        -------
        raw_state, summary, steps
            The training weights (where the inference ones are an EMA of them), summary
            scalars for the run's log, and the last step number.
        """
        raise NotImplementedError

    def _report(self, summary: dict[str, float]) -> None:
        """Print what the user should see after a verbose fit."""

    def _record(self, cfg: dict, spec: dict) -> dict[str, Any]:
        from camp.policies import method_of

        params = self.get_params()
        return {"class": type(self).__name__,
                "method": method_of(type(self).__name__, params) or self._method,
                "params": params, "config": cfg, "spec": spec}

    def _prepare(self, dataset: Any) -> tuple[dict, dict, Normalizer, torch.nn.Module, Any]:
        """What a fit starts from: the resolved configuration, the data spec, the normalizer,
        the freshly initialised network and the flat data (:mod:`camp.data.flat`)."""
        cfg = self._resolved_config()
        device = resolve_device(self.device)
        ds = self._load_dataset(dataset)
        spec = self._data_spec(ds, cfg)
        episodes = [ep for ep in ds.episodes if len(ep.actions) > 0]
        relative = relative_reference(cfg.get("relative_actions"), spec["obs"],
                                      spec["lowdim_keys"], spec["action_dim"])
        if relative is not None:  # only then: the fingerprints of other runs stay as they were
            spec["relative_reference"] = list(relative)
        normalizer = fit_normalizer(episodes, spec["lowdim_keys"], relative,
                                    int(cfg.get("horizon", 1)))
        if cfg.get("relative_obs"):
            spec["relative_obs_affine"] = relative_obs_affine(
                episodes, cfg["relative_obs"], spec["obs"], spec["lowdim_keys"], normalizer)
        spec["target_dims"] = [int(d) for d in normalizer.varying("action").tolist() or [0]]
        spec["env_id"] = getattr(ds, "env_id", None)
        spec["env_kwargs"] = jsonable(getattr(ds, "env_kwargs", {}) or {})
        net = self._build_network(cfg, spec, device)
        data = build_flat_data(episodes, spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                               normalizer, cfg["horizon"], cfg["n_obs_steps"], net, device,
                               relative)
        return cfg, spec, normalizer, net, data

    def fit(self, dataset: Any, run_dir: str | Path | None = None,
            save_every_minutes: float = 5.0, snapshot_every: int = 0,
            memory_from: str | Path | None = None) -> "BasePolicy":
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
        snapshot_every
            With a ``run_dir``, save the policy as it would be if training stopped there (its
            EMA weights) every this many head steps, as ``snapshots/step_<N>/`` with a
            ``snapshot.json`` of the step and the CPU time so far: the points of a learning
            curve (:mod:`camp.evaluation.curves`). 0 takes none. Training is not changed.
        memory_from
            CAMP only: a ``pretrained_memory.pt`` (or the run folder of a fit that wrote one)
            of this setting up to its head-training hyperparameters, on the same data and seed;
            the fit takes its memory pretraining from there instead of repeating it, and ends
            as it would have (:mod:`camp.policies.camp.pretrained`). Another setting's file is
            refused, naming what differs.

        Returns
        -------
        self
        """
        from camp import distributed

        distributed.setup(resolve_device(self.device))  # a no-op unless torchrun started us
        cfg, spec, normalizer, net, data = self._prepare(dataset)
        device = resolve_device(self.device)
        rdir = Path(run_dir) if run_dir is not None else None
        main = distributed.is_main()  # only rank 0 of a multi-process fit writes the run folder
        state = None
        if rdir is not None:  # before anything is written there: a refused state loses nothing
            state = TrainState(rdir, fingerprint(self._method, int(self.seed), jsonable(cfg),
                                                 jsonable(spec), data.actions),
                               every_s=60.0 * float(save_every_minutes), writer=main,
                               rank=distributed.rank())
            state.load()
        history: list[dict] = []
        logger = MetricLogger(rdir if main else None, history)
        if rdir is not None and main:
            (rdir / "config.json").write_text(json.dumps(jsonable(self._record(cfg, spec)),
                                                         indent=2))
        with state if state is not None else contextlib.nullcontext(), \
                contextlib.closing(logger), distributed.data_parallel(state):
            # with several processes: this one's share of each batch and its own data stream
            trainer = self._trainer(net, data,
                                    distributed.split_batches(cfg, distributed.world_size()),
                                    distributed.stream_seed(int(self.seed)), logger,
                                    bool(self.verbose) and main, state)
            self._attach_pretraining(trainer, cfg, spec, data, memory_from)
            if rdir is not None and snapshot_every > 0 and main:
                trainer.snapshot = _Snapshots(self, rdir / "snapshots", int(snapshot_every),
                                              net, normalizer, cfg, spec)
            raw_state, summary, steps = self._train(trainer)
            logger.log("summary", steps, {f"summary/{k}": v for k, v in summary.items()})
        net.eval()
        self.model_ = net
        self.raw_state_ = raw_state
        self.normalizer_ = normalizer
        self.config_ = cfg
        self.spec_ = spec
        self.history_ = {"metrics": history, "summary": summary}
        self.device_ = device
        self._init_inference()
        if self.verbose and main:
            self._report(summary)
        if rdir is not None:
            if main:
                self.save(rdir / "checkpoint")
            self.run_dir_ = rdir
            state.remove()
            if state.stop_requested:  # asked to stop after the last step: the fit is saved
                raise KeyboardInterrupt(f"stopped as asked; the finished fit is in "
                                        f"{rdir / 'checkpoint'}")
        return self

    def _attach_pretraining(self, trainer: Any, cfg: dict, spec: dict, data: Any,
                            memory_from: str | Path | None) -> None:
        """Where a method with a memory pretraining keeps it and takes it (CAMP); the others
        have none to take."""
        if memory_from is not None:
            raise ValueError(f"{self._method} has no memory pretraining to take from "
                             f"{memory_from}: memory_from (--memory-from) is for CAMP")

    # --- inference -------------------------------------------------------------------------------
    def _init_inference(self) -> None:
        """Rebuild what inference caches (after fit, load and unpickling)."""

    def _obs_tensors(self, obs: Any) -> tuple[torch.Tensor, dict[str, torch.Tensor], int, bool]:
        """Raw observation -> normalized low-dim ``(N, D)``, ``uint8`` CHW images per camera,
        ``N``, and whether the observation was batched."""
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
        raise NotImplementedError

    def _start(self, state: dict[str, np.ndarray] | None, n: int, episode_start: Any
               ) -> dict[str, np.ndarray]:
        """A copy of the caller's state (a fresh one when None) with the rows whose episode
        starts reset."""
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
            if k not in self._kept_on_reset:
                state[k][start] = fresh[k][start]
        return state

    def _executed(self, executed: Any, n: int) -> np.ndarray:
        """The raw executed action of :meth:`observe` as ``(n, A)``, checked."""
        action = np.asarray(executed, np.float32).reshape(n, -1)
        if action.shape[1] != self.spec_["action_dim"]:
            raise ValueError(f"action has {action.shape[1]} values per row; this policy "
                             f"acts with {self.spec_['action_dim']}")
        return action

    def _advance(self, obs: Any, state: dict[str, np.ndarray] | None, episode_start: Any,
                 deterministic: bool, executed: Any
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """One env step of :meth:`predict` (``executed`` None) or :meth:`observe`."""
        raise NotImplementedError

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
            Seeded sampling noise where the policy samples (see its docstring) when True.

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
        override): whatever the policy keeps of the past (memory, observation and action
        history) advances with the executed action, as in training, and no chunk is planned;
        the action queue is emptied, so the next :meth:`predict` plans afresh. ``action`` is
        raw, ``(A,)`` or ``(N, A)`` like the observation.
        """
        return self._advance(obs, state, episode_start, True, action)[1]

    def as_policy(self, deterministic: bool = True) -> "RolloutPolicy":
        """A stateful policy for rollout loops: ``reset()`` between episodes, ``act(obs)``."""
        self._check_fitted()
        return RolloutPolicy(self, deterministic)

    # --- persistence -----------------------------------------------------------------------------
    def save(self, path: str | Path, inference_only: bool = False) -> Path:
        """Write the fitted estimator to a folder (``config.json``, ``model.safetensors`` with the
        inference weights, ``model_raw.safetensors``, ``normalizer.json``, ``meta.json``,
        ``history.json``).

        ``inference_only`` leaves out the training weights and the per-step history (it keeps
        the training summary, e.g. CAMP's ``L_rec`` before finetuning, which ``camp-cli probe``
        reports): the folder acts exactly the same and is half the size (the checkpoints the
        repository ships).
        """
        from safetensors.torch import save_file

        self._check_fitted()
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        record = self._record(self.config_, self.spec_)
        (path / "config.json").write_text(json.dumps(jsonable(record), indent=2))
        save_file({k: v.detach().cpu().contiguous() for k, v in self.model_.state_dict().items()},
                  str(path / "model.safetensors"))
        if not inference_only:
            save_file({k: v.detach().cpu().contiguous() for k, v in self.raw_state_.items()},
                      str(path / "model_raw.safetensors"))
        history = (self.history_ if not inference_only
                   else {"metrics": [], "summary": (self.history_ or {}).get("summary", {})})
        (path / "history.json").write_text(json.dumps(jsonable(history)))
        (path / "normalizer.json").write_text(json.dumps(self.normalizer_.to_dict(), indent=2))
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
    def _upgrade_state(cls, state: dict[str, torch.Tensor], version: int
                       ) -> dict[str, torch.Tensor]:
        """The weights of a checkpoint of an older format version as this class names them."""
        return state

    @classmethod
    def load(cls, path: str | Path, device: str | None = None) -> "BasePolicy":
        """Load a folder written by :meth:`save`, or a run folder holding ``checkpoint/``.

        The class recorded in the folder is returned, whichever class ``load`` is called on
        (``CAMP.load`` of a Diffusion Policy checkpoint gives a ``DiffusionPolicy``).

        Parameters
        ----------
        path
            The folder.
        device
            Overrides the saved ``device`` parameter (e.g. ``"cpu"`` for a GPU-trained model).
        """
        from safetensors.torch import load_file

        from camp.policies import policy_class

        path = saved_folder(path)
        meta_path = path / "meta.json"
        if not meta_path.exists():
            raise FileNotFoundError(f"{path} is not a saved policy (no meta.json); save one with "
                                    f"est.save(path) or train with `camp-cli train`")
        meta = json.loads(meta_path.read_text())
        version = meta.get("format_version")
        if meta.get("format") != FORMAT_NAME or version not in READABLE_VERSIONS:
            import camp

            raise ValueError(
                f"{path} is a {meta.get('format')} checkpoint of format version {version}, this "
                f"camp ({camp.__version__}) reads {FORMAT_NAME} format version "
                f"{' or '.join(map(str, READABLE_VERSIONS))}: retrain it, or load it with camp "
                f"{meta.get('camp', '?')}, which wrote it")
        config = json.loads((path / "config.json").read_text())
        klass = policy_class(config["class"])
        params = dict(config["params"])
        unknown = set(params) - set(klass._param_names())
        if unknown:
            raise ValueError(f"{path}: the {config['class']} saved there has parameters "
                             f"{sorted(unknown)} that this camp's {config['class']} does not "
                             f"take; load it with camp {meta.get('camp', '?')}, which wrote it")
        for f in dataclasses.fields(klass):
            if str(f.type).startswith("tuple") and params.get(f.name) is not None:
                params[f.name] = tuple(params[f.name])
        if device is not None:
            params["device"] = device
        est = klass(**params)
        cfg, spec = {**klass._legacy_defaults, **config["config"]}, config["spec"]
        for k in spec["obs"]:
            spec["obs"][k]["shape"] = tuple(spec["obs"][k]["shape"])
        dev = resolve_device(est.device)
        net = est._build_network(cfg, spec, dev)
        state = klass._upgrade_state(load_file(str(path / "model.safetensors"), device=str(dev)),
                                     version)
        net.load_state_dict(state)
        net.eval()
        raw_path = path / "model_raw.safetensors"
        est.model_ = net
        est.raw_state_ = (klass._upgrade_state(load_file(str(raw_path)), version)
                          if raw_path.exists() else dict(state))
        est.normalizer_ = Normalizer.from_dict(json.loads((path / "normalizer.json").read_text()))
        est.config_, est.spec_, est.device_ = cfg, spec, dev
        hist_path = path / "history.json"
        est.history_ = json.loads(hist_path.read_text()) if hist_path.exists() else {}
        est._init_inference()
        return est

    def __getstate__(self) -> dict:
        # inference caches (a torch generator, a traced module) are not picklable everywhere;
        # they are rebuilt on unpickle
        d = dict(self.__dict__)
        for key in self._transient:
            d.pop(key, None)
        return d

    def __setstate__(self, d: dict) -> None:
        self.__dict__.update(d)
        if hasattr(self, "model_"):
            self._init_inference()


class _Snapshots:
    """Saves the policy every ``every`` head steps (see ``fit(snapshot_every=...)``).

    A snapshot is the policy with the EMA weights of that step, saved like the final one, so
    that ``evaluate_policy`` takes its folder. The CPU time in ``snapshot.json`` counts this
    process's time since the fit started, plus the previous snapshot's when a resumed fit
    starts after one (an estimate across a stop: time lost to the stop is not counted).
    """

    def __init__(self, policy: "BasePolicy", root: Path, every: int, net: torch.nn.Module,
                 normalizer: Any, cfg: dict, spec: dict) -> None:
        self.policy, self.root, self.every = policy, root, every
        self.net, self.normalizer, self.cfg, self.spec = net, normalizer, cfg, spec
        self.t0, self.wall0 = time.process_time(), time.time()
        done = sorted(root.glob("step_*/snapshot.json")) if root.exists() else []
        last = json.loads(done[-1].read_text()) if done else {}
        self.cpu_offset = float(last.get("cpu_s", 0.0))
        self.wall_offset = float(last.get("wall_s", 0.0))
        self.last_step = int(last.get("step", 0))

    def __call__(self, step: int, ema: Any) -> None:
        if step % self.every or step <= self.last_step:
            return
        folder = self.root / f"step_{step:07d}"
        raw = {k: v.detach().clone() for k, v in self.net.state_dict().items()}
        was_training = self.net.training
        ema.copy_to(self.net.parameters())
        snap = copy.copy(self.policy)
        snap.model_, snap.raw_state_, snap.normalizer_ = self.net, raw, self.normalizer
        snap.config_, snap.spec_, snap.device_ = self.cfg, self.spec, resolve_device(self.policy.device)
        snap.history_ = {"metrics": [], "summary": {"snapshot_step": step}}
        self.net.eval()
        snap.save(folder)
        self.net.load_state_dict(raw)
        self.net.train(was_training)
        info = {"step": step, "cpu_s": self.cpu_offset + time.process_time() - self.t0,
                "wall_s": self.wall_offset + time.time() - self.wall0}
        (folder / "snapshot.json").write_text(json.dumps(info))
        self.last_step = step


def saved_folder(path: str | Path) -> Path:
    """The saved policy in ``path``: the folder itself, or the ``checkpoint/`` of a run folder
    of ``camp-cli train``."""
    path = Path(path)
    if not (path / "meta.json").exists() and (path / "checkpoint" / "meta.json").exists():
        path = path / "checkpoint"
    return path


def setting_differences(model_dir: str | Path, est: BasePolicy) -> dict[str, tuple[Any, Any]]:
    """``{key: (saved, asked)}`` where the policy saved in ``model_dir`` was trained with another
    value than ``est`` would train with (its preset and overrides resolved).

    A key the saved config lacks takes the value models had before it existed where that is
    known (``type(est)._legacy_defaults``) and is not compared otherwise. Raises ``ValueError``
    naming the folder when its ``config.json`` cannot be read.
    """
    path = Path(model_dir) / "config.json"
    try:
        record = json.loads(path.read_text())
        saved = record.get("config")
    except (OSError, ValueError, AttributeError) as e:
        raise ValueError(f"{path} is unreadable ({e}): delete {model_dir} to train it again") from e
    if not isinstance(saved, dict):
        return {}
    asked = jsonable(est._resolved_config())
    saved = {**jsonable(type(est)._legacy_defaults), **saved}
    # the policy class and training seed are beside the config (a variant's switches are in it)
    for key, value in (("class", type(est).__name__), ("seed", int(est.seed))):
        there = record.get(key, (record.get("params") or {}).get(key))
        if there is not None:
            saved[key], asked[key] = there, value
    common = sorted(set(saved) & set(asked))
    return {k: (saved[k], asked[k]) for k in common if saved[k] != asked[k]}


def describe_differences(differ: dict[str, tuple[Any, Any]], most: int = 4) -> str:
    """``"lr=0.002 there, 0.001 here, ..."``: the first ``most`` of :func:`setting_differences`."""
    return ", ".join(f"{k}={a!r} there, {b!r} here" for k, (a, b) in list(differ.items())[:most])


def load(path: str | Path, device: str | None = None) -> BasePolicy:
    """Load any saved policy (a saved folder, or a run folder holding ``checkpoint/``)."""
    return BasePolicy.load(path, device=device)


def load_policy(path: str | Path, deterministic: bool = True, device: str | None = None
                ) -> "RolloutPolicy":
    """A rollout policy (``reset()`` / ``act(obs)``) from a saved folder."""
    return load(path, device=device).as_policy(deterministic=deterministic)


def trained_obs_mode(path: str | Path) -> str | None:
    """The observation mode of the demonstrations a saved policy was trained on (None when the
    folder does not record one), so that an evaluation can default to it."""
    try:
        cfg = json.loads((saved_folder(path) / "config.json").read_text())
        return cfg["spec"]["env_kwargs"].get("obs_mode")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


class RolloutPolicy:
    """Stateful wrapper for rollout loops: holds the policy's state (memory, histories, the
    action queue).

    Raw env observations in, raw actions out; call :meth:`reset` at every episode start (the
    evaluator does). Batched observations work as in :meth:`BasePolicy.predict`.
    """

    def __init__(self, estimator: BasePolicy, deterministic: bool = True) -> None:
        self.estimator = estimator
        self.deterministic = deterministic
        self.state: dict[str, np.ndarray] | None = None
        self._key = 0

    def reset(self, seed: int | None = None) -> None:
        """Forget everything: the next ``act`` starts a fresh episode. ``seed`` (the episode's,
        say) keys the deterministic noise of a sampling policy, so that episodes do not all
        draw the same."""
        self.state = None
        self._key = 0 if seed is None else int(seed)

    def _episode_state(self) -> dict[str, np.ndarray] | None:
        """The state to step from: at an episode's first step, a fresh one keyed by the seed
        (None, a fresh unkeyed state, when reset had no seed)."""
        if self.state is None and self._key:
            state = self.estimator.initial_state(1)
            if "noise_key" in state:
                state["noise_key"][:] = self._key
                self.state = state
        return self.state

    def act(self, obs: Any) -> np.ndarray:
        """The action for this observation."""
        action, self.state = self.estimator.predict(obs, self._episode_state(), None,
                                                    self.deterministic)
        return action

    def observe(self, obs: Any, action: Any) -> None:
        """Record a step someone else drove (see :meth:`BasePolicy.observe`); the next ``act``
        replans from there."""
        self.state = self.estimator.observe(obs, action, self._episode_state())
