"""A plain Gymnasium view of a Memory-Manip-Bench task: numpy, unbatched, project observation keys.

ManiSkill environments are batched and speak torch; :class:`ManiSkillAdapter` wraps one
(``num_envs=1``, ``physx_cpu``) so that ``gymnasium.utils.env_checker.check_env``, the experts,
the CLI and the policies see ordinary numpy observations and actions.

Conventions (docs/architecture.md):

- ``obs_mode="state"``: ``{"state": visible low-dimensional state, "proprio": (7,)}``;
  ``obs_mode="rgb"``: ``{"third_rgb": (H, W, 3) uint8, "wrist_rgb": (H, W, 3) uint8, "proprio": (7,)}``.
  ``proprio`` is the TCP position and XYZ Euler angles in the robot base frame (the frame of the
  action) and the gripper state (1 open, -1 closed).
- ``info["is_success"]`` (bool) on every step, ``info["success"]`` (ManiSkill's name, kept),
  ``info["failure"]`` (``None`` or the task's failure-mode name), ``info["elapsed_steps"]``.
- Episodes terminate on success or failure (``terminated=True``) unless the env is made with
  ``ignore_terminations=True`` (ManiSkill's evaluation convention: run to the time limit and
  report success once / at the end); they are truncated at the task's ``max_episode_steps``.
- ``env.unwrapped`` is the adapter itself: ``get_state()`` / ``set_state()`` use ManiSkill's
  ``get_state_dict`` layout without the batch dimension (each leaf is a 1-D float array), with
  the hidden variable under ``"task"``; ``privileged_info()`` gives the hidden variable;
  ``recording_env_info()`` gives what ManiSkill's ``replay_trajectory`` reads from the .json;
  ``base_env`` is the ManiSkill environment.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

OBS_MODES = ("state", "rgb")
#: ManiSkill sensor uid -> project observation key
CAMERA_KEYS = {"third_camera": "third_rgb", "hand_camera": "wrist_rgb"}


def _to_numpy_tree(x: Any, drop_batch: bool) -> Any:
    if isinstance(x, dict):
        return {k: _to_numpy_tree(v, drop_batch) for k, v in x.items()}
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    x = np.asarray(x)
    return x[0] if drop_batch else x


def _leaves_in_name_order(tree: dict, prefix: tuple = ()) -> list[tuple[tuple, np.ndarray]]:
    """``(path, leaf)`` of a state tree, groups and leaves sorted by name as h5py lists them."""
    out = []
    for k in sorted(tree):
        v = tree[k]
        out += (_leaves_in_name_order(v, prefix + (k,)) if isinstance(v, dict)
                else [(prefix + (k,), np.asarray(v).reshape(-1))])
    return out


def _to_batched_tree(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _to_batched_tree(v) for k, v in x.items()}
    x = np.asarray(x)
    # the saved per-step layout has no batch dim; ManiSkill wants (1, D)
    return torch.as_tensor(x[None] if x.ndim == 1 else x)


class ManiSkillAdapter(gym.Env):
    """Numpy/Gymnasium adapter around one Memory-Manip-Bench ManiSkill environment.

    Parameters
    ----------
    task_id : registered ManiSkill id, e.g. ``"MemoryManip/OpenDoor-v1"``.
    obs_mode : ``"state"`` or ``"rgb"``.
    render_mode : ``None`` or ``"rgb_array"`` (a 384x384 view from ManiSkill's render camera).
    ignore_terminations : never terminate, only truncate at the time limit (ManiSkill eval style).
    camera_size : height and width of both cameras in ``rgb`` mode.
    max_episode_steps : override of the task's time limit.
    sim_backend, render_backend : ManiSkill backends; the defaults run on any CPU machine.
    **task_kwargs : passed to the ManiSkill task constructor (e.g. ``robot_init_qpos_noise``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task_id: str,
        obs_mode: str = "state",
        render_mode: str | None = None,
        ignore_terminations: bool = False,
        camera_size: int = 128,
        max_episode_steps: int | None = None,
        sim_backend: str = "physx_cpu",
        render_backend: str = "sapien_cpu",
        **task_kwargs: Any,
    ):
        import mani_skill.envs  # noqa: F401  (registers ManiSkill's own envs; harmless here)

        import maniskill_tasks  # noqa: F401  (registers ours)

        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.task_id = task_id
        self.obs_mode = obs_mode
        self.render_mode = render_mode
        self.ignore_terminations = ignore_terminations
        self._env_kwargs = dict(
            obs_mode=obs_mode,
            control_mode="pd_ee_pose",
            reward_mode="sparse",
            sim_backend=sim_backend,
            render_backend=render_backend,
            robot_uids="panda_wristcam",
            **task_kwargs,
        )
        if camera_size != 128:
            self._env_kwargs["sensor_configs"] = dict(width=int(camera_size), height=int(camera_size))
        self.max_episode_steps = int(max_episode_steps or gym.spec(task_id).max_episode_steps)
        # a spec of our own, so that code which dispatches on env.spec.id (camp.envs.make_expert) works
        self.spec = gym.envs.registration.EnvSpec(
            id=task_id, entry_point="maniskill_tasks:make_env", max_episode_steps=self.max_episode_steps,
            kwargs=dict(task_id=task_id, obs_mode=obs_mode, render_mode=render_mode,
                        ignore_terminations=ignore_terminations, camera_size=camera_size, **task_kwargs),
        )
        try:
            ms_env = gym.make(task_id, render_mode=render_mode, **self._env_kwargs)
        except RuntimeError as err:
            if "physical device" in str(err).lower() or "vulkan" in str(err).lower():
                raise RuntimeError(
                    "SAPIEN found no Vulkan device. On a CPU machine install Mesa's lavapipe >= 24.3 "
                    "(Debian 12: `apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1`, "
                    "or run scripts/setup.sh); `vulkaninfo --summary` must list llvmpipe."
                ) from err
            raise
        self.base_env = ms_env.unwrapped
        self._ms_wrapped = ms_env
        self.action_space = gym.spaces.Box(
            low=self.base_env.single_action_space.low.astype(np.float32),
            high=self.base_env.single_action_space.high.astype(np.float32),
            dtype=np.float32,
        )
        dim = int(self.base_env.visible_state().shape[0])
        spaces: dict[str, gym.Space] = {}
        if obs_mode == "state":
            spaces["state"] = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        else:
            for cam in CAMERA_KEYS.values():
                spaces[cam] = gym.spaces.Box(0, 255, (camera_size, camera_size, 3), np.uint8)
        spaces["proprio"] = gym.spaces.Box(-np.inf, np.inf, (7,), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    # ---------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        ms_obs, ms_info = self.base_env.reset(seed=seed, options=options or {})
        info = self._info(ms_info)
        return self._obs(ms_obs), info

    def step(self, action):
        action = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        ms_obs, _reward, _term, _trunc, ms_info = self.base_env.step(action)
        info = self._info(ms_info)
        reward = float(info["is_success"])
        terminated = False
        if not self.ignore_terminations:
            terminated = bool(info["is_success"] or info["failure"] is not None)
        truncated = int(info["elapsed_steps"]) >= self.max_episode_steps
        return self._obs(ms_obs), reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            raise RuntimeError("render() needs the env made with render_mode='rgb_array'")
        frame = self.base_env.render()
        return _to_numpy_tree(frame, drop_batch=True).astype(np.uint8)

    def close(self):
        self.base_env.close()

    # ---------------------------------------------------------------- project extras
    def get_state(self) -> dict:
        """Full simulator state (ManiSkill ``get_state_dict`` layout, no batch dim), hidden variable under ``"task"``."""
        return _to_numpy_tree(self.base_env.get_state_dict(), drop_batch=True)

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (or one step of a recorded ``env_states`` group)."""
        self.base_env.set_state_dict(_to_batched_tree(state))

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current simulator state (what ``step`` would return), e.g. after :meth:`set_state`."""
        return self._obs(self.base_env.get_obs())

    @property
    def episode(self) -> Any:
        """The episode's layout and hidden variable (the task definition's episode dataclass; privileged)."""
        return self.base_env.episode

    def render_cameras(self) -> dict[str, np.ndarray]:
        """The two observation cameras' RGB images now, ``{"third_rgb", "wrist_rgb"}``, in any ``obs_mode``.

        The same pictures an ``obs_mode="rgb"`` env returns in its observation (same sensors, same
        renderer), rendered on demand: a ``state``-mode env can then show a few chosen frames
        (frame strips, hiding and evidence tests) without paying for a render at every step.
        """
        data = self.base_env._get_obs_sensor_data()
        return {key: _to_numpy_tree(data[uid]["rgb"], drop_batch=True).astype(np.uint8)
                for uid, key in CAMERA_KEYS.items()}

    def privileged_info(self) -> dict:
        """The hidden variable(s) and task progress (for experts and tests; never for policies)."""
        return self.base_env.privileged_info()

    def memory_targets(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """What a policy's memory has to hold, from flat ``env_states`` rows ``(S, D)`` of a
        recording as :func:`camp.data.load_dataset` reads it (h5py lists groups in name order):
        the task-state entries the rules name in ``MEMORY_KEYS`` (the search tasks' ``status``
        of each alternative, Open-Door's ``handle_visits``), and what the rules derive from the
        task state (``derived_memory_targets``: Button-Lightbulb's buttons known to be wrong,
        Block-Swap's places A and B);
        ``{}`` where they name none. ``camp-cli probe`` asks whether a trained memory holds them."""
        keys = tuple(getattr(self.base_env, "MEMORY_KEYS", ()))
        derive = getattr(self.base_env, "derived_memory_targets", None)
        if not keys and derive is None:
            return {}
        layout, width = {}, 0
        for path, leaf in _leaves_in_name_order(self.get_state()):
            layout[path] = slice(width, width + leaf.size)
            width += leaf.size
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != width:
            raise ValueError(f"env_states rows of shape {states.shape[1:]}; {self.task_id}'s are "
                             f"({width},): are these states of another task?")
        out = {k: states[:, layout[("task", k)]] for k in keys}
        if derive is not None:
            out.update(derive({path[1]: states[:, cols] for path, cols in layout.items()
                               if path[0] == "task" and len(path) == 2}))
        return out

    def progress(self) -> dict[str, float]:
        """The task's progress measures now (drawers opened, cubes placed, ...; never for policies):
        :func:`camp.evaluation.rollouts.rollout` records their maximum and final value per episode."""
        return self.base_env.progress()

    def recording_env_info(self) -> dict:
        """``env_info`` for a ManiSkill trajectory .json, as ``replay_trajectory`` reads it."""
        return {
            "env_id": self.task_id,
            "env_kwargs": dict(self._env_kwargs),
            "max_episode_steps": self.max_episode_steps,
        }

    @property
    def control_mode(self) -> str:
        """ManiSkill control mode of the actions (``"pd_ee_pose"``), for trajectory files."""
        return str(self.base_env.control_mode)

    @property
    def control_freq(self) -> int:
        """Actions per simulated second."""
        return int(self.base_env.control_freq)

    # ---------------------------------------------------------------- conversion
    def _obs(self, ms_obs: dict) -> dict[str, np.ndarray]:
        proprio = self.base_env.proprio().astype(np.float32)
        if self.obs_mode == "state":
            return {"state": self.base_env.visible_state().astype(np.float32), "proprio": proprio}
        out = {}
        for uid, key in CAMERA_KEYS.items():
            out[key] = ms_obs["sensor_data"][uid]["rgb"][0].cpu().numpy().astype(np.uint8)
        out["proprio"] = proprio
        return out

    def _info(self, ms_info: dict) -> dict[str, Any]:
        success = bool(ms_info["success"].reshape(-1)[0])
        fail = bool(ms_info["fail"].reshape(-1)[0]) if "fail" in ms_info else False
        elapsed = ms_info["elapsed_steps"]
        elapsed = int(elapsed.reshape(-1)[0]) if isinstance(elapsed, torch.Tensor) else int(elapsed)
        return {
            "is_success": success,
            "success": success,
            "failure": (self.base_env.FAILURE_NAME or "fail") if fail else None,
            "elapsed_steps": elapsed,
        }
