"""The project's one on-disk demonstration format: :class:`Episode`, :class:`Dataset`, writer and loader.

The layout is ManiSkill's trajectory format, so that ManiSkill's own ``replay_trajectory`` tool
works on our 3D tasks and one loader serves every task:

``FILE.h5``
    one group ``traj_<i>`` per episode, holding ``actions (T, A)``, ``obs`` (a dataset for an
    array observation or a group of datasets for a dict observation, ``T + 1`` rows: the
    observation before each action and the final one), ``env_states`` (``T + 1`` rows, a dataset
    or nested groups), ``success``, ``terminated``, ``truncated`` and ``rewards`` (``T`` rows),
    and, in noise-injected demonstrations only, ``expert_actions (T, A)``: what the expert
    commanded at each step, while ``actions`` holds what was executed (the expert's action plus
    the injected noise), so that replaying ``actions`` still reproduces the episode exactly.
``FILE.json``
    ``format`` (name and version), ``env_info`` (``env_id``, ``env_kwargs``,
    ``max_episode_steps``), ``episodes`` (per episode ``episode_id``, ``episode_seed``,
    ``reset_kwargs``, ``control_mode``, ``elapsed_steps``, ``success``), ``expert``
    (``attempts``, ``successes``) and ``versions``.

A plain array observation is loaded under the key ``"state"`` (2-D) or ``"pixels"`` (image), so
that code downstream only ever sees dicts of named parts. Nested observation groups (ManiSkill's
own files in an image mode: ``obs/agent/qpos``, ``obs/sensor_data/<camera>/rgb``, ...) are
flattened into named parts by the rule of :mod:`camp.data.maniskill_obs`, the same one the envs
and the drop-in agent apply to live observations.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping

import h5py
import numpy as np

from camp.data.maniskill_obs import flatten_observation, is_nested

FORMAT_NAME = "camp-trajectory"
FORMAT_VERSION = 2
#: Versions this loader reads: v1 is v2 without ``expert_actions`` (v2 added it; a v1 reader
#: would have trained on the noisy executed actions of a noise-injected file, hence the bump).
READABLE_VERSIONS = (1, 2)

class DatasetError(ValueError):
    """A dataset file is missing, corrupt, of another format version, or inconsistent."""


@dataclass
class Episode:
    """One demonstration.

    Attributes
    ----------
    obs
        Named observation parts, each with ``T + 1`` rows (ManiSkill recordings, ours) or ``T``
        rows (imported data without a final observation). Row ``t`` is what the agent saw before
        taking ``actions[t]``.
    actions
        ``(T, A)`` float32 actions, as sent to the environment (absolute targets).
    expert_actions
        ``(T, A)`` the expert's own actions where noise was injected into the executed ones
        (DART-style demonstrations), else None. Policies learn to output these (the correction
        from where the noise led) and remember ``actions`` (what the robot did).
    seed
        The ``reset(seed=...)`` that reproduces the episode, when known.
    success
        Whether the episode ended in success.
    env_states
        Full simulator states, ``T + 1`` rows (an array or nested dict of arrays), when recorded.
    info
        Free-form per-episode metadata (the json entry, the source file...).
    """

    obs: dict[str, np.ndarray]
    actions: np.ndarray
    seed: int | None = None
    success: bool = True
    env_states: Any = None
    info: dict = field(default_factory=dict)
    expert_actions: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.actions = np.asarray(self.actions, dtype=np.float32)
        if self.actions.ndim != 2:
            raise DatasetError(f"actions must be (T, A), got shape {self.actions.shape}")
        t = len(self.actions)
        if self.expert_actions is not None:
            self.expert_actions = np.asarray(self.expert_actions, dtype=np.float32)
            if self.expert_actions.shape != self.actions.shape:
                raise DatasetError(f"expert_actions has shape {self.expert_actions.shape}, "
                                   f"actions {self.actions.shape}: they must match")
        for key, value in self.obs.items():
            if isinstance(value, Mapping):
                raise DatasetError(
                    f"observation '{key}' is a nested group ({key}/{'/'.join(list(value)[:3])}"
                    f"...), not an array: flatten ManiSkill's nested observations into named "
                    f"parts with camp.data.maniskill_obs.flatten_observation (load_dataset "
                    f"does this for .h5 files)")
            if len(value) not in (t, t + 1):
                raise DatasetError(
                    f"observation '{key}' has {len(value)} rows for {t} actions; "
                    f"expected {t} or {t + 1} (one per action, plus optionally the final one)"
                )

    @property
    def length(self) -> int:
        """Number of actions ``T``."""
        return len(self.actions)

    @property
    def label_actions(self) -> np.ndarray:
        """The actions a policy should learn to output: the expert's where noise was injected."""
        return self.actions if self.expert_actions is None else self.expert_actions

    def step_obs(self) -> dict[str, np.ndarray]:
        """Observations aligned with the actions: ``T`` rows each (the final one dropped)."""
        return {k: v[: self.length] for k, v in self.obs.items()}


@dataclass
class Dataset:
    """A list of episodes and what produced them."""

    episodes: list[Episode]
    env_id: str | None = None
    env_kwargs: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[Episode]:
        return iter(self.episodes)

    def __getitem__(self, i: int) -> Episode:
        return self.episodes[i]

    @property
    def obs_keys(self) -> list[str]:
        return list(self.episodes[0].obs) if self.episodes else []

    @property
    def action_dim(self) -> int:
        return int(self.episodes[0].actions.shape[1]) if self.episodes else 0

    @property
    def n_steps(self) -> int:
        return int(sum(ep.length for ep in self.episodes))

    def subset(self, n: int) -> "Dataset":
        """The first ``n`` episodes (for data-scaling runs)."""
        if n > len(self.episodes):
            raise DatasetError(f"asked for {n} episodes but the dataset holds {len(self.episodes)}")
        return Dataset(self.episodes[:n], self.env_id, dict(self.env_kwargs), dict(self.meta))


# ---------------------------------------------------------------------------------------------
# writing


def json_path_for(h5_path: str | Path) -> Path:
    """The ``.json`` that belongs beside a trajectory ``.h5``."""
    return Path(h5_path).with_suffix(".json")


def versions() -> dict[str, str]:
    """Versions of what made a file, recorded for reproducibility."""
    import camp

    out = {"camp": camp.__version__, "python": platform.python_version(), "numpy": np.__version__,
           "h5py": h5py.__version__}
    for mod in ("pymunk", "gymnasium", "torch", "mani_skill", "sapien"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # not installed, or no __version__: nothing to record
            pass
    return out


def _write_tree(group: h5py.Group, name: str, value: Any, compress: bool) -> None:
    if isinstance(value, Mapping):
        sub = group.create_group(name)
        for k, v in value.items():
            _write_tree(sub, k, v, compress)
        return
    arr = np.asarray(value)
    kw = {}
    if compress and arr.ndim >= 3 and arr.dtype == np.uint8:
        kw = {"compression": "gzip", "compression_opts": 4}
    group.create_dataset(name, data=arr, **kw)


def _read_tree(node: h5py.Group | h5py.Dataset) -> Any:
    if isinstance(node, h5py.Dataset):
        return node[()]
    return {k: _read_tree(node[k]) for k in node.keys()}


def stack_steps(steps: list[Any]) -> Any:
    """Stack a list of per-step observations/states (arrays or nested dicts) along a new axis 0."""
    first = steps[0]
    if isinstance(first, Mapping):
        return {k: stack_steps([s[k] for s in steps]) for k in first}
    return np.stack([np.asarray(s) for s in steps])


class DatasetWriter:
    """Write episodes one by one into a ``.h5`` + ``.json`` pair.

    The ``.json`` is rewritten on :meth:`close`; use the writer as a context manager so a crash
    still leaves a readable file with the episodes written so far.
    """

    def __init__(self, path: str | Path, env_id: str, env_kwargs: dict | None = None,
                 max_episode_steps: int | None = None, control_mode: str | None = None,
                 source: dict | None = None, compress_images: bool = True) -> None:
        self.path = Path(path)
        if self.path.suffix != ".h5":
            raise ValueError(f"dataset path must end in .h5, got {self.path}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._h5 = h5py.File(self.path, "w")
        self.env_info = {"env_id": env_id, "env_kwargs": dict(env_kwargs or {}),
                         "max_episode_steps": max_episode_steps}
        self.control_mode = control_mode
        self.source = dict(source or {})
        self.compress_images = compress_images
        self.episodes: list[dict] = []
        self.expert = {"attempts": 0, "successes": 0}

    def add_episode(self, obs: Any, actions: np.ndarray, env_states: Any = None,
                    rewards: np.ndarray | None = None, terminated: np.ndarray | None = None,
                    truncated: np.ndarray | None = None, success: np.ndarray | None = None,
                    seed: int | None = None, reset_kwargs: dict | None = None,
                    extra: dict | None = None, expert_actions: np.ndarray | None = None) -> int:
        """Append one episode; per-step arrays have ``T`` rows, ``obs``/``env_states`` ``T + 1``.

        ``expert_actions``: the expert's commands where ``actions`` (executed) carry injected noise.

        Returns the episode id.
        """
        actions = np.asarray(actions, dtype=np.float32)
        t = len(actions)
        eid = len(self.episodes)
        g = self._h5.create_group(f"traj_{eid}")
        g.create_dataset("actions", data=actions)
        if expert_actions is not None:
            expert_actions = np.asarray(expert_actions, dtype=np.float32)
            if expert_actions.shape != actions.shape:
                raise ValueError(f"expert_actions {expert_actions.shape} != actions {actions.shape}")
            g.create_dataset("expert_actions", data=expert_actions)
        _write_tree(g, "obs", obs, self.compress_images)
        if env_states is not None:
            _write_tree(g, "env_states", env_states, False)
        zeros = np.zeros(t, dtype=bool)
        g.create_dataset("rewards", data=np.zeros(t, np.float32) if rewards is None
                         else np.asarray(rewards, np.float32))
        g.create_dataset("terminated", data=zeros if terminated is None else np.asarray(terminated, bool))
        g.create_dataset("truncated", data=zeros if truncated is None else np.asarray(truncated, bool))
        succ = zeros if success is None else np.asarray(success, bool)
        g.create_dataset("success", data=succ)
        entry = {"episode_id": eid, "episode_seed": seed,
                 "reset_kwargs": dict(reset_kwargs if reset_kwargs is not None else {"seed": seed}),
                 "control_mode": self.control_mode, "elapsed_steps": t,
                 "success": bool(succ[-1]) if t else False}
        entry.update(extra or {})
        self.episodes.append(entry)
        self._h5.flush()
        return eid

    def meta(self) -> dict:
        return {"format": {"name": FORMAT_NAME, "version": FORMAT_VERSION},
                "env_info": self.env_info, "expert": dict(self.expert), "source": self.source,
                "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                "versions": versions(), "episodes": self.episodes}

    def close(self) -> None:
        if self._h5 is None:
            return
        self._h5.close()
        self._h5 = None
        json_path_for(self.path).write_text(json.dumps(self.meta(), indent=2))

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# reading


def _obs_dict(node: Any, env_id: str | None = None) -> dict[str, np.ndarray]:
    if isinstance(node, dict):
        return flatten_observation(node, env_id) if is_nested(node) else node
    arr = np.asarray(node)
    return {"state" if arr.ndim == 2 else "pixels": arr}


def read_meta(path: str | Path) -> dict:
    """Read and check the ``.json`` beside a trajectory file."""
    path = Path(path)
    jpath = json_path_for(path)
    if not jpath.exists():
        raise DatasetError(f"{jpath} is missing: a dataset is a .h5 with a .json beside it "
                           f"(re-collect with `camp-cli collect`)")
    try:
        meta = json.loads(jpath.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{jpath} is not valid JSON ({e}); the file is corrupt: "
                           f"re-collect with `camp-cli collect`") from e
    fmt = meta.get("format")
    if fmt is None:
        # A ManiSkill-made trajectory (its RecordEpisode tool): same layout, no version stamp.
        meta["format"] = {"name": "maniskill", "version": None}
    elif fmt.get("name") != FORMAT_NAME or fmt.get("version") not in READABLE_VERSIONS:
        raise DatasetError(
            f"{path} is format {fmt.get('name')} v{fmt.get('version')}, this camp reads "
            f"{FORMAT_NAME} v{'/v'.join(map(str, READABLE_VERSIONS))}: re-collect it, or use "
            f"the camp version that wrote it ({meta.get('versions', {}).get('camp', 'unknown')})")
    if "episodes" not in meta or "env_info" not in meta:
        raise DatasetError(f"{jpath} lacks 'episodes' or 'env_info'; not a trajectory index")
    return meta


def load_dataset(path: str | Path | Dataset, episodes: int | None = None,
                 obs_keys: list[str] | None = None, load_env_states: bool = False) -> Dataset:
    """Load a trajectory file into a :class:`Dataset`.

    Parameters
    ----------
    path
        The ``.h5`` (its ``.json`` must lie beside it), a Diffusion Policy ``.zarr`` replay buffer,
        or an already loaded :class:`Dataset` (returned as is).
    episodes
        Load only the first ``episodes`` episodes.
    obs_keys
        Load only these observation parts (all when None).
    load_env_states
        Also read the simulator states (needed for replay checks, not for training).
    """
    if isinstance(path, Dataset):
        return path if episodes is None else path.subset(episodes)
    path = Path(path)
    if path.suffix == ".zarr" or (path.is_dir() and (path / "meta" / "episode_ends").exists()):
        from camp.data.zarr_import import import_diffusion_policy_zarr

        ds = import_diffusion_policy_zarr(path)
        return ds if episodes is None else ds.subset(episodes)
    if not path.exists():
        raise DatasetError(f"{path} does not exist (collect demonstrations with `camp-cli collect`)")
    meta = read_meta(path)
    entries = meta["episodes"][: episodes] if episodes is not None else meta["episodes"]
    out: list[Episode] = []
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DatasetError(f"{path} cannot be opened as HDF5 ({e}): the file is corrupt or "
                           f"truncated; re-collect it with `camp-cli collect`") from e
    with f:
        for entry in entries:
            name = f"traj_{entry['episode_id']}"
            if name not in f:
                raise DatasetError(f"{path}: the .json lists {name} but the .h5 has no such group "
                                   f"(the two files do not belong together, or the .h5 is truncated)")
            g = f[name]
            if "obs" not in g or (isinstance(g["obs"], h5py.Group) and not len(g["obs"])):
                raise DatasetError(
                    f"{path}/{name} holds no observations (recorded with obs_mode='none', as "
                    f"ManiSkill's motion planner does): record them by replaying it, e.g. "
                    f"`python -m mani_skill.trajectory.replay_trajectory --traj-path {path} "
                    f"-o state --save-traj`, and load the file that writes")
            try:
                obs = _obs_dict(_read_tree(g["obs"]), meta["env_info"].get("env_id"))
                if obs_keys is not None:
                    missing = [k for k in obs_keys if k not in obs]
                    if missing:
                        raise DatasetError(f"{path}/{name}: no observation parts {missing}; "
                                           f"it has {sorted(obs)}")
                    obs = {k: obs[k] for k in obs_keys}
                actions = g["actions"][()]
                labels = g["expert_actions"][()] if "expert_actions" in g else None
                success = g["success"][()] if "success" in g else np.zeros(len(actions), bool)
                states = _read_tree(g["env_states"]) if load_env_states and "env_states" in g else None
            except (OSError, KeyError) as e:
                raise DatasetError(f"{path}/{name} is unreadable ({e}); the file is corrupt") from e
            if entry.get("elapsed_steps") not in (None, len(actions)):
                raise DatasetError(f"{path}/{name}: the .json says {entry['elapsed_steps']} steps, "
                                   f"the .h5 holds {len(actions)} actions")
            ep = Episode(obs=obs, actions=actions, seed=entry.get("episode_seed"),
                         success=bool(success[-1]) if len(success) else bool(entry.get("success")),
                         env_states=states, info=dict(entry), expert_actions=labels)
            out.append(ep)
    env = meta["env_info"]
    return Dataset(out, env.get("env_id"), dict(env.get("env_kwargs") or {}), meta)
