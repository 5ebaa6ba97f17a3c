"""Stock ManiSkill 3 tasks (``PickCube-v1``, ``PushCube-v1``, any registered id) as the
project's numpy envs, and ManiSkill's motion-planning solutions as their demonstrator.

The env contract (``docs/architecture.md``) for a stock task, :class:`StockManiSkillEnv`:

* ``obs_mode="state"``: ManiSkill's own flat state vector ``(D,)`` float32 (what its ``state``
  mode and its state-mode trajectory files hold; a policy reads it as the part ``state``);
  ``obs_mode="rgb"``: the named parts of :func:`camp.data.maniskill_obs.flatten_observation`,
  ``{"state": agent and extra leaves, "<camera>_rgb": (H, W, 3) uint8, ...}``.
* actions in the env's ManiSkill control mode (default ``pd_joint_pos``, what ManiSkill's motion
  planner emits; ``pd_ee_pose`` and every other mode of the robot work for demonstrations that
  come in them).
* ``info["is_success"]`` from the task's ``success``, ``info["failure"]`` ``"fail"`` where the
  task reports ``fail``; episodes terminate on either unless ``ignore_terminations=True``
  (ManiSkill's evaluation convention) and are truncated at ``max_episode_steps``: by default
  :data:`EPISODE_STEPS` where listed (the limits ManiSkill's own Diffusion Policy baseline
  evaluates motion-planned demonstrations with: their plans take 60-80 steps, longer than the
  registered 50), else the registered limit.
* a reset without a seed draws one from the env's generator (which the last seeded reset
  seeded), so that it is reproducible too;
* the scene is rebuilt at every reset (``reconfiguration_freq=1``, as ManiSkill's evaluation
  scripts do on the CPU): PhysX keeps contact caches across resets, and without the rebuild an
  episode's outcome could depend on the episodes before it, so serial and parallel evaluations
  would disagree.
* ``get_state()`` / ``set_state()``: ManiSkill's ``get_state_dict`` without the batch dimension;
  ``privileged_info()`` is empty (a stock task hides nothing); ``recording_env_info()`` is what
  ManiSkill's ``replay_trajectory`` reads.

:class:`MotionPlanningExpert` runs ManiSkill's motion-planning solution of the task (mplib 0.1.1;
it needs numpy < 2, which the project pins) in a second, observation-free copy of the env from
the same seed, and replays the planned actions open loop: same seed, same actions, same states.
In ``pd_ee_pose`` it converts each planned joint target to the end-effector pose it reaches
(forward kinematics of the target, as ManiSkill's ``replay_trajectory -c pd_ee_pose`` does),
with the first XYZ Euler angle in ``[0, 2 pi)`` as in the Memory-Manip tasks (the hand points
down, at pi: in ``(-pi, pi]`` the demonstrations' targets flip between -pi and pi, and a DP
trained on them reached 0/50 on PickCube-v1).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from camp.data.maniskill_obs import flatten_observation

#: episode limits for motion-planned demonstrations (ManiSkill's Diffusion Policy baseline,
#: ``examples/baselines/diffusion_policy``: ``--max_episode_steps 100`` for both)
EPISODE_STEPS: dict[str, int] = {"PickCube-v1": 100, "PushCube-v1": 100}

OBS_MODES = ("state", "rgb")
#: control modes the motion-planning expert can emit
EXPERT_CONTROL_MODES = ("pd_joint_pos", "pd_ee_pose")


def registered_ids() -> list[str]:
    """Every ManiSkill 3 task id registered here (ManiSkill's own and the project's)."""
    import mani_skill.envs  # noqa: F401  (registers ManiSkill's tasks)
    from mani_skill.utils.registration import REGISTERED_ENVS

    return sorted(REGISTERED_ENVS)


def is_registered(task_id: str) -> bool:
    """Whether ``task_id`` is a registered ManiSkill 3 task."""
    return task_id in registered_ids()


def motion_planning_solutions() -> dict[str, Any]:
    """ManiSkill's motion-planning solutions: task id -> ``solve(env, seed, debug, vis)``."""
    from mani_skill.examples.motionplanning.panda.run import MP_SOLUTIONS

    return dict(MP_SOLUTIONS)


#: recorded ManiSkill kwargs that describe the recording setup rather than the task: an env made
#: again from a recording sets these itself
_SETUP_KWARGS = ("obs_mode", "render_mode", "sim_backend", "render_backend", "reward_mode",
                 "reconfiguration_freq", "human_render_camera_configs", "viewer_camera_configs",
                 "max_episode_steps", "num_envs")


def task_kwargs(recorded: dict) -> dict:
    """The kwargs of a recording's ``env_info.env_kwargs`` that make the same task again
    (control mode, camera configuration, robot, task options), for :class:`StockManiSkillEnv`."""
    return {k: v for k, v in dict(recorded or {}).items() if k not in _SETUP_KWARGS}


def _numpy_tree(x: Any) -> Any:
    """A batched (one env) torch/numpy tree without its batch dimension, as numpy."""
    if isinstance(x, dict):
        return {k: _numpy_tree(v) for k, v in x.items()}
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x)[0]


def _torch_tree(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _torch_tree(v) for k, v in x.items()}
    return torch.as_tensor(np.asarray(x)[None])


def _first(x: Any) -> Any:
    return x.reshape(-1)[0].item() if isinstance(x, torch.Tensor) else np.asarray(x).reshape(-1)[0]


class StockManiSkillEnv(gym.Env):
    """One stock ManiSkill 3 task as a plain numpy Gymnasium env (see the module docstring).

    Parameters
    ----------
    task_id
        A registered ManiSkill id, e.g. ``"PickCube-v1"``.
    obs_mode
        ``"state"`` or ``"rgb"``.
    render_mode
        ``None`` or ``"rgb_array"``.
    control_mode
        ManiSkill control mode of the actions.
    ignore_terminations
        Run to the time limit (ManiSkill's evaluation convention).
    max_episode_steps
        Time limit; None: :data:`EPISODE_STEPS` or the registered one.
    camera_size
        Height and width of every camera in ``rgb`` mode (None: the task's).
    sim_backend, render_backend
        ManiSkill backends; the defaults run on any CPU machine.
    **task_kwargs
        Passed to the ManiSkill task (``robot_uids``, ...).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, task_id: str, obs_mode: str = "state", render_mode: str | None = None,
                 control_mode: str = "pd_joint_pos", ignore_terminations: bool = False,
                 max_episode_steps: int | None = None, camera_size: int | None = None,
                 sim_backend: str = "physx_cpu", render_backend: str = "sapien_cpu",
                 **task_kwargs: Any) -> None:
        import mani_skill.envs  # noqa: F401
        from mani_skill.utils.registration import REGISTERED_ENVS

        if task_id not in REGISTERED_ENVS:
            raise ValueError(f"{task_id!r} is not a registered ManiSkill 3 task "
                             f"(`camp-cli tasks --maniskill` lists them)")
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES} for a stock ManiSkill task, "
                             f"got {obs_mode!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        spec = REGISTERED_ENVS[task_id]
        cls = spec.cls
        modes = tuple(getattr(cls, "SUPPORTED_REWARD_MODES", ("sparse",)))
        self.task_id, self.obs_mode, self.render_mode = task_id, obs_mode, render_mode
        self.ignore_terminations = bool(ignore_terminations)
        self.max_episode_steps = int(max_episode_steps or EPISODE_STEPS.get(task_id)
                                     or spec.max_episode_steps or 1000)
        self._task_kwargs = dict(task_kwargs)
        if camera_size is not None:
            self._task_kwargs["sensor_configs"] = dict(width=int(camera_size),
                                                       height=int(camera_size))
        self._env_kwargs = dict(obs_mode=obs_mode, control_mode=control_mode,
                                reward_mode="sparse" if "sparse" in modes else "none",
                                sim_backend=sim_backend, render_backend=render_backend,
                                reconfiguration_freq=1, **self._task_kwargs)
        # the project's own spec, so that code dispatching on env.spec.id (make_expert) works
        self.spec = gym.envs.registration.EnvSpec(
            id=task_id, entry_point="camp.maniskill.stock:StockManiSkillEnv",
            max_episode_steps=self.max_episode_steps,
            kwargs=dict(task_id=task_id, obs_mode=obs_mode, control_mode=control_mode,
                        ignore_terminations=self.ignore_terminations, **task_kwargs))
        try:
            self.base_env = gym.make(task_id, render_mode=render_mode,
                                     **self._env_kwargs).unwrapped
        except RuntimeError as err:
            if "physical device" in str(err).lower() or "vulkan" in str(err).lower():
                raise RuntimeError(
                    "SAPIEN found no Vulkan device. On a CPU machine install Mesa's lavapipe "
                    ">= 24.3 (Debian 12: `apt-get install -t bookworm-backports "
                    "mesa-vulkan-drivers libvulkan1`, or run scripts/setup.sh)") from err
            raise
        if self.base_env.num_envs != 1:
            raise ValueError("StockManiSkillEnv runs one env; for many, use ManiSkill's "
                             "vector env with camp.maniskill.ManiSkillAgent")
        space = self.base_env.single_action_space
        self.action_space = gym.spaces.Box(low=np.asarray(space.low, np.float32),
                                           high=np.asarray(space.high, np.float32),
                                           dtype=np.float32)
        first = self._obs(self.base_env.get_obs())
        if isinstance(first, dict):
            self.observation_space = gym.spaces.Dict({
                k: (gym.spaces.Box(0, 255, v.shape, np.uint8) if v.dtype == np.uint8
                    else gym.spaces.Box(-np.inf, np.inf, v.shape, np.float32))
                for k, v in first.items()})
        else:
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, first.shape, np.float32)

    # ---------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:  # drawn from the generator the last seeded reset set: reproducible
            seed = int(self.np_random.integers(2 ** 31))
        obs, info = self.base_env.reset(seed=seed, options=options or {})
        return self._obs(obs), self._info(info)

    def step(self, action):
        action = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        obs, _reward, _term, _trunc, info = self.base_env.step(action)
        info = self._info(info)
        terminated = (not self.ignore_terminations
                      and bool(info["is_success"] or info["failure"] is not None))
        truncated = info["elapsed_steps"] >= self.max_episode_steps
        return self._obs(obs), float(info["is_success"]), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            raise RuntimeError("render() needs the env made with render_mode='rgb_array'")
        return _numpy_tree(self.base_env.render()).astype(np.uint8)

    def close(self):
        self.base_env.close()

    # ---------------------------------------------------------------- project extras
    def get_state(self) -> dict:
        """The full simulator state (ManiSkill's ``get_state_dict``, no batch dimension)."""
        return _numpy_tree(self.base_env.get_state_dict())

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (or a step of a recorded ``env_states``)."""
        self.base_env.set_state_dict(_torch_tree(state))

    def privileged_info(self) -> dict:
        """A stock task has no hidden variable."""
        return {}

    def recording_env_info(self) -> dict:
        """``env_info`` for a trajectory .json, as ManiSkill's ``replay_trajectory`` reads it."""
        return {"env_id": self.task_id, "env_kwargs": dict(self._env_kwargs),
                "max_episode_steps": self.max_episode_steps}

    @property
    def control_mode(self) -> str:
        """ManiSkill control mode of the actions."""
        return str(self.base_env.control_mode)

    # ---------------------------------------------------------------- conversion
    def _obs(self, obs: Any) -> Any:
        if self.obs_mode == "state":
            return _numpy_tree(obs).astype(np.float32)
        parts = flatten_observation(obs, self.task_id)
        return {k: (_numpy_tree(v).astype(np.uint8) if k.endswith("_rgb")
                    else _numpy_tree(v).astype(np.float32)) for k, v in parts.items()}

    @staticmethod
    def _info(info: dict) -> dict:
        success = bool(_first(info["success"])) if "success" in info else False
        fail = bool(_first(info["fail"])) if "fail" in info else False
        return {"is_success": success, "success": success, "failure": "fail" if fail else None,
                "elapsed_steps": int(_first(info["elapsed_steps"]))}


class _ActionLog(gym.Wrapper):
    """Records the actions a motion-planning solution sends (and, for ``pd_ee_pose``, the
    end-effector pose each joint target reaches)."""

    def __init__(self, env: gym.Env, ee_link_index: int | None) -> None:
        super().__init__(env)
        self.actions: list[np.ndarray] = []
        self._ee = ee_link_index
        self._pin = None

    def step(self, action):
        out = self.env.step(action)
        action = np.asarray(action.cpu() if isinstance(action, torch.Tensor) else action,
                            np.float32).reshape(-1)
        self.actions.append(action if self._ee is None else self._ee_action(action))
        return out

    def _ee_action(self, action: np.ndarray) -> np.ndarray:
        from mani_skill.utils.geometry import rotation_conversions as rc
        from mani_skill.utils.structs.pose import Pose

        ctrl = self.env.unwrapped.agent.controller
        arm = ctrl.controllers["arm"]
        if self._pin is None:
            self._pin = ctrl.articulation.create_pinocchio_model()
        qpos = ctrl.articulation.get_qpos()
        qpos[:, arm.active_joint_indices] = arm._target_qpos
        self._pin.compute_forward_kinematics(qpos.cpu().numpy()[0])
        pose = Pose.create(ctrl.articulation.pose.sp * self._pin.get_link_pose(self._ee))
        base = ctrl.articulation.pose.p[0]
        euler = rc.matrix_to_euler_angles(rc.quaternion_to_matrix(pose.q[0]), "XYZ")
        euler = euler.cpu().numpy().astype(np.float64)
        # the first angle in [0, 2 pi): a hand pointing down is at pi, where (-pi, pi] cuts, and
        # targets flipping between -pi and pi are two modes for a policy to learn, not one
        euler[0] = np.mod(euler[0], 2 * np.pi)
        n_arm = len(arm.active_joint_indices)
        return np.concatenate([(pose.p[0] - base).cpu().numpy(), euler,
                               action[n_arm:]]).astype(np.float32)


class MotionPlanningExpert:
    """ManiSkill's motion-planning solution of a stock task as a project expert
    (``reset(seed)``, ``act(obs, info)``; see the module docstring).

    Parameters
    ----------
    env
        A :class:`StockManiSkillEnv` in ``pd_joint_pos`` or ``pd_ee_pose``.

    Attributes
    ----------
    planned_success
        Whether the plan of the current episode solved the task in the planning copy.
    """

    #: the plan is made at reset and replayed: noise on the executed actions would not be
    #: corrected (collect_demonstrations refuses action_noise with it)
    open_loop = True

    def __init__(self, env: gym.Env) -> None:
        base = env.unwrapped
        if not isinstance(base, StockManiSkillEnv):
            raise TypeError("MotionPlanningExpert drives a camp.maniskill.StockManiSkillEnv")
        solutions = motion_planning_solutions()
        if base.task_id not in solutions:
            raise ValueError(
                f"ManiSkill has no motion-planning solution for {base.task_id} (it has one for "
                f"{', '.join(sorted(solutions))}); bring demonstrations: ManiSkill's own "
                f"trajectory files load with camp.data.load_dataset")
        if base.control_mode not in EXPERT_CONTROL_MODES:
            raise ValueError(
                f"the motion planner emits {' or '.join(EXPERT_CONTROL_MODES)} actions, this env "
                f"runs {base.control_mode}: collect in pd_joint_pos and convert with ManiSkill's "
                f"`python -m mani_skill.trajectory.replay_trajectory --traj-path FILE.h5 -c "
                f"{base.control_mode} --save-traj`")
        self.env = base
        self._solve = solutions[base.task_id]
        self._planner_env: gym.Env | None = None
        self._plan: list[np.ndarray] = []
        self._i = 0
        self.planned_success = False

    def _planning_env(self) -> gym.Env:
        if self._planner_env is None:
            kw = dict(self.env._env_kwargs)
            kw.update(obs_mode="none", control_mode="pd_joint_pos")
            kw.pop("sensor_configs", None)
            self._planner_env = gym.make(self.env.task_id, render_mode=None, **kw)
        return self._planner_env

    def reset(self, seed: int | None = None) -> None:
        """Plan the episode that ``env.reset(seed=seed)`` starts."""
        if seed is None:
            raise ValueError("MotionPlanningExpert.reset needs the episode's seed (it plans "
                             "that episode in a copy of the env)")
        ee = None
        if self.env.control_mode == "pd_ee_pose":
            ee = int(self.env.base_env.agent.controller.controllers["arm"].ee_link.index)
        log = _ActionLog(self._planning_env(), ee)
        try:
            res = self._solve(log, seed=int(seed), debug=False, vis=False)
        except Exception:  # the solutions raise where planning fails; that episode is dropped
            res = -1
        self.planned_success = (not isinstance(res, int)) and bool(_first(res[-1]["success"]))
        self._plan, self._i = log.actions, 0

    def act(self, obs: Any, info: dict) -> np.ndarray:
        """The next planned action (the last one held once the plan is done)."""
        if not self._plan:  # planning failed before the first step: stand still
            return np.zeros(self.env.action_space.shape, np.float32)
        action = self._plan[min(self._i, len(self._plan) - 1)]
        self._i += 1
        return action


TASK_IDS: tuple[str, ...] = ()  # any registered id; camp.envs asks is_registered


def make_env(task_id: str, obs_mode: str = "state", render_mode: str | None = None,
             **kw: Any) -> StockManiSkillEnv:
    """A stock ManiSkill task as a numpy env (``kw``: :class:`StockManiSkillEnv`'s)."""
    return StockManiSkillEnv(task_id, obs_mode=obs_mode, render_mode=render_mode, **kw)


def make_expert(env: gym.Env) -> MotionPlanningExpert:
    """ManiSkill's motion-planning solution for ``env``'s task."""
    return MotionPlanningExpert(env)
