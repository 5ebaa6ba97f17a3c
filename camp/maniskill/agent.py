"""A trained policy as the agent of a ManiSkill user's own evaluation loop.

:class:`ManiSkillAgent` takes what ManiSkill gives and returns what it wants:

* observations as ManiSkill batches them: a flat ``state`` tensor ``(N, D)``, a nested dict
  (``agent``, ``extra``, ``sensor_data/<camera>/rgb``: mapped to the policy's parts by the rule
  of :mod:`camp.data.maniskill_obs`, or by ``obs_map``), or named parts; torch (any device) or
  numpy;
* one memory per parallel env: row ``i`` of the policy state belongs to env ``i``; the rows whose
  episode ended are reset (:meth:`ManiSkillAgent.reset` with the ``done`` mask, or
  ``episode_start`` on :meth:`ManiSkillAgent.get_action`), the others carry on;
* actions as a float32 torch tensor ``(N, A)`` on the env's device (``.cpu().numpy()`` for a
  gymnasium vector env, as ManiSkill's own evaluation script does on the CPU).

Auto-resets. ManiSkill's GPU vector env resets a finished env within the step that ended it
(the observation returned is already the next episode's): ``agent.reset(done)`` after that step
starts the rows afresh at the next call. A gymnasium 1.0 vector env (ManiSkill's CPU evaluation:
:func:`make_cpu_vector_env`) resets on the *next* step and ignores that step's action; the agent
knows this from the env and lets those rows sit out one call (their action is ignored anyway)
before they start. A bare env reset by hand: call ``agent.reset()`` after ``env.reset()``.

The Memory-Manip tasks run on the CPU simulator only (per-episode joint limits), one env per
process: several of them run as a gymnasium vector env of single envs (:func:`make_cpu_vector_env`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
import torch

from camp.data.maniskill_obs import flatten_observation, is_nested, leaves, state_layout


def _numpy(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {k: _numpy(v) for k, v in x.items()}
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def _device_of(obs: Any) -> torch.device | None:
    if isinstance(obs, torch.Tensor):
        return obs.device
    if isinstance(obs, Mapping):
        for v in obs.values():
            d = _device_of(v)
            if d is not None:
                return d
    return None


def _next_step_autoreset(env: Any) -> bool:
    """Whether ``env`` resets a finished sub-env on the step after (gymnasium's vector envs;
    ManiSkill's GPU vector env resets within the step)."""
    if not isinstance(env, gym.vector.VectorEnv):
        return False
    mode = str((getattr(env, "metadata", None) or {}).get("autoreset_mode", "")).lower()
    if mode:
        return "next" in mode
    return isinstance(env, (gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv))


class ManiSkillAgent:
    """A camp policy for ManiSkill evaluation loops (see the module docstring).

    Parameters
    ----------
    policy
        The folder of a saved policy (``camp-cli train``), or a fitted estimator.
    env
        The env the loop steps (a ManiSkill env, ManiSkill's vector env, or a gymnasium vector
        env of single envs): gives the action device, the auto-reset convention, and for a
        multi-part policy on a flat ``state`` observation where each part lies.
    obs_map
        ``{policy part: path}`` for parts the rule does not name, e.g.
        ``{"third_rgb": "sensor_data/base_camera/rgb"}`` (a path into a nested observation, or
        a key of a dict of named parts).
    device
        Where the actions go (default: the env's, else the observation's, else the CPU).
    deterministic
        Seeded inference noise (see :meth:`camp.base.BasePolicy.predict`).
    seed
        Keys the noise of the episodes: the ``k``-th episode started gets key
        ``seed * 1_000_000 + k + 1`` unless :meth:`reset` is given the episodes' seeds.
    """

    def __init__(self, policy: Any, env: Any = None, obs_map: Mapping[str, str] | None = None,
                 device: str | torch.device | None = None, deterministic: bool = True,
                 seed: int = 0) -> None:
        if isinstance(policy, (str, Path)):
            from camp.base import load

            policy = load(policy)
        policy = getattr(policy, "estimator", policy)  # a RolloutPolicy: its estimator
        if not hasattr(policy, "predict") or not hasattr(policy, "spec_"):
            raise TypeError(f"ManiSkillAgent needs a fitted camp policy or its saved folder, got "
                            f"{type(policy).__name__}")
        self.policy = policy
        self.env = env
        self.obs_map = dict(obs_map or {})
        self.deterministic = bool(deterministic)
        self.spec = policy.spec_
        self.env_id = self.spec.get("env_id")
        self.keys = list(self.spec["obs_keys"])
        env_device = getattr(getattr(env, "unwrapped", env), "device", None) if env is not None \
            else None
        self.device = torch.device(device) if device is not None else (
            env_device if isinstance(env_device, torch.device) else None)
        self.next_step_autoreset = _next_step_autoreset(env)
        self._key0 = int(seed) * 1_000_000
        self._episodes = 0
        self._layout: dict[str, slice] | None = None
        self.state: dict[str, np.ndarray] | None = None
        self._start = None   # rows that start an episode at the next call
        self._skip = None    # rows whose next observation is a finished episode's (next-step reset)
        self._keys = None    # noise keys given to reset(seeds=...)

    # --- episode bookkeeping ---------------------------------------------------------------------
    def reset(self, mask: Any = None, seeds: Any = None) -> None:
        """Rows ``mask`` (all when None) start a new episode: their memory, observation history
        and action queue are cleared at their first observation of it.

        Parameters
        ----------
        mask
            ``(N,)`` bools (a ``done`` mask; torch or numpy) or None for every row.
        seeds
            The new episodes' seeds (one per row, or per row of ``mask``); they key the
            deterministic noise as :func:`camp.evaluation.evaluate_policy` does, so that an
            episode gives the same actions here as there.
        """
        if mask is None:
            self.state, self._start, self._skip = None, None, None
            self._keys = None if seeds is None else np.asarray(_numpy(seeds), np.int64).reshape(-1)
            return
        mask = np.asarray(_numpy(mask), bool).reshape(-1)
        if self.state is None:
            return  # nothing started yet: the first call starts every row
        if self.next_step_autoreset:
            self._skip = mask | (self._skip if self._skip is not None else False)
        else:
            self._start = mask | (self._start if self._start is not None else False)
        if seeds is not None:
            seeds = np.asarray(_numpy(seeds), np.int64).reshape(-1)
            keys = np.zeros(len(mask), np.int64) if self._keys is None else self._keys
            keys[mask] = seeds if len(seeds) == int(mask.sum()) else seeds[mask]
            self._keys = keys

    def _new_keys(self, rows: np.ndarray, n: int) -> np.ndarray:
        keys = []
        for r in rows:
            if self._keys is not None and len(self._keys) == n and self._keys[r]:
                keys.append(int(self._keys[r]))
                self._keys[r] = 0
            else:
                self._episodes += 1
                keys.append(self._key0 + self._episodes)
        return np.asarray(keys, np.int64)

    # --- observations ----------------------------------------------------------------------------
    def _state_layout(self) -> dict[str, slice]:
        """Where the policy's parts lie in a flat ``state`` vector, from one unflattened
        observation of the env."""
        if self._layout is None:
            tree = None
            base = getattr(self.env, "unwrapped", None)
            if base is not None and hasattr(base, "get_obs") and hasattr(base, "obs_mode"):
                tree = base.get_obs(unflattened=True)
            elif self.env is not None and hasattr(self.env, "call"):
                tree = self.env.call("get_obs", None, True)[0]
            if tree is None:
                raise ValueError(
                    f"this policy reads the parts {self.keys} and got one flat state vector: "
                    f"pass the env to ManiSkillAgent(policy, env) (the agent reads where each "
                    f"part lies from it), or make the env with obs_mode='state_dict'")
            self._layout = state_layout(_numpy(tree), self.env_id)
        return self._layout

    def policy_observation(self, obs: Any) -> dict[str, np.ndarray]:
        """The policy's named parts, batched ``(N, ...)`` numpy, from a ManiSkill observation."""
        obs = _numpy(obs)
        if isinstance(obs, Mapping):
            flat_leaves = leaves(obs) if is_nested(obs) else dict(obs)
            parts = dict(flatten_observation(obs, self.env_id)) if is_nested(obs) else dict(obs)
            for key, path in self.obs_map.items():
                if path not in flat_leaves:
                    raise ValueError(f"obs_map[{key!r}] = {path!r} is not in the observation; it "
                                     f"has {sorted(flat_leaves)}")
                parts[key] = flat_leaves[path]
        else:
            arr = np.asarray(obs)
            if arr.ndim == 1:
                arr = arr[None]
            want = self.spec["obs"]
            if len(self.keys) == 1 and want[self.keys[0]]["kind"] == "lowdim":
                parts = {self.keys[0]: arr}
            else:
                parts = {k: arr[:, sl] for k, sl in self._state_layout().items()}
        missing = [k for k in self.keys if k not in parts]
        if missing:
            raise ValueError(
                f"the observation has no parts {missing} for this policy (trained on {self.keys} "
                f"of {self.env_id}); it has {sorted(parts)}: make the env in the observation mode "
                f"of the demonstrations, or map them with obs_map={{part: path}}")
        out = {}
        for k in self.keys:
            a = np.asarray(parts[k])
            if self.spec["obs"][k]["kind"] == "lowdim":
                a = a.reshape(a.shape[0], -1).astype(np.float32)
            out[k] = a
        return out

    # --- acting ----------------------------------------------------------------------------------
    def get_action(self, obs: Any, episode_start: Any = None) -> torch.Tensor:
        """The batched action for this step.

        Parameters
        ----------
        obs
            The env's observation (batched; see the module docstring).
        episode_start
            ``(N,)`` bools: rows whose episode starts at this observation, besides those
            :meth:`reset` marked.

        Returns
        -------
        torch.Tensor
            ``(N, A)`` float32 on the env's device.
        """
        parts = self.policy_observation(obs)
        n = len(next(iter(parts.values())))
        device = self.device or _device_of(obs) or torch.device("cpu")
        if self.state is None or len(self.state["t"]) != n:
            self.state = self.policy.initial_state(n)
            start = np.ones(n, bool)
            self._start = self._skip = None
        else:
            start = np.zeros(n, bool) if self._start is None else self._start.copy()
        if episode_start is not None:
            start |= np.asarray(_numpy(episode_start), bool).reshape(-1)
        skip = np.zeros(n, bool) if self._skip is None else self._skip.copy()
        start &= ~skip
        rows = np.nonzero(start)[0]
        if len(rows):
            self.state["noise_key"][rows] = self._new_keys(rows, n)
        kept = {k: v[skip].copy() for k, v in self.state.items()} if skip.any() else None
        action, self.state = self.policy.predict(parts, self.state, episode_start=start,
                                                 deterministic=self.deterministic)
        if kept is not None:  # a finished episode's last observation: the env ignores the action
            for k, v in kept.items():
                self.state[k][skip] = v
            action = np.array(action, copy=True)
            action[skip] = 0.0
        # rows that sat out start at the next call, when the env has reset them
        self._start = skip if skip.any() else None
        self._skip = None
        return torch.as_tensor(np.asarray(action, np.float32), device=device)

    __call__ = get_action


def _single_env(env_id: str, ignore_terminations: bool, record_metrics: bool,
                env_kwargs: dict) -> gym.Env:
    import mani_skill.envs  # noqa: F401
    from mani_skill.utils.wrappers import CPUGymWrapper

    try:  # the project's Memory-Manip tasks register on import
        import maniskill_tasks  # noqa: F401
    except ImportError:
        pass
    kw = {"reconfiguration_freq": 1, "sim_backend": "physx_cpu", **env_kwargs}
    env = gym.make(env_id, num_envs=1, **kw)
    return CPUGymWrapper(env, ignore_terminations=ignore_terminations,
                         record_metrics=record_metrics)


def make_cpu_vector_env(env_id: str, num_envs: int, ignore_terminations: bool = True,
                        record_metrics: bool = True, **env_kwargs: Any) -> gym.vector.VectorEnv:
    """``num_envs`` single CPU ManiSkill envs as one gymnasium vector env, each in its own
    process (one in this process when ``num_envs`` is 1), as ManiSkill's CPU evaluation builds
    them: ``gym.make(env_id, num_envs=1, reconfiguration_freq=1, **env_kwargs)`` under
    ManiSkill's ``CPUGymWrapper`` (``info["episode"]`` holds ``success_once`` and
    ``success_at_end``). ``reset(seed=s)`` seeds env ``i`` with ``s + i``.
    """
    from functools import partial

    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    thunk = partial(_single_env, env_id, ignore_terminations, record_metrics, dict(env_kwargs))
    if num_envs == 1:
        return gym.vector.SyncVectorEnv([thunk])
    return gym.vector.AsyncVectorEnv([thunk] * num_envs, context="forkserver")
