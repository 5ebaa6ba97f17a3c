"""The ManiSkill 3 binding shared by every Memory-Manip-Bench task.

:class:`MemoryManipEnv` is a ManiSkill ``BaseEnv`` with what the tasks have in common: the table
scene, the Panda with its wrist camera at :data:`~memory_manip.common.ROBOT_BASE_POS`,
a fixed third-person camera, sparse rewards, the hidden variable and task progress kept in the
saved simulator state (``get_state_dict()["task"]``) so that ManiSkill's state save/restore and its
``replay_trajectory`` tool keep it, and numpy accessors (:meth:`proprio`, :meth:`visible_state`,
:meth:`privileged_info`) for the adapter. A task subclass builds its objects, places them from the
simulator-free definition, and evaluates success with the definition's predicate.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.scene_builder.table import TableSceneBuilder

from memory_manip.common import (
    GRIPPER_MAX_WIDTH,
    ROBOT_BASE_POS,
    ROBOT_HOME_QPOS,
    ROBOT_QPOS_NOISE,
    draw_episode,
    gripper_state_from_width,
    quat_to_euler_xyz,
)


def _np(x: Any) -> np.ndarray:
    """Torch tensor / array-like -> float64 numpy array on the CPU."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


class MemoryManipEnv(BaseEnv):
    """Base class of the Memory-Manip-Bench tasks (not registered itself).

    Subclasses implement ``_build_task_scene``, ``_place_task_scene`` (at reset),
    ``_apply_hidden`` (after reset and after a state restore), ``_task_vectors`` /
    ``_set_task_vectors`` (the non-physical task state), ``visible_state`` and ``_evaluate_np``.
    Only CPU simulation with one environment is supported (``physx_cpu``, ``num_envs=1``): the
    tasks change joint limits per episode, which the GPU backend does not allow.
    """

    SUPPORTED_ROBOTS = ["panda_wristcam"]
    SUPPORTED_REWARD_MODES = ("sparse", "none")
    #: failure-mode name reported in ``info["failure"]`` when ``evaluate()["fail"]`` is true
    FAILURE_NAME: str | None = None
    #: finger joint positions at reset (0.04 open, 0.0 closed)
    HOME_FINGER_QPOS: float = 0.04
    #: number of alternatives the expert searches through in random order (0: no search)
    N_SEARCH: int = 0
    #: Third-person camera placement (world frame) and vertical field of view. Every task sets its
    #: own, framed so that the task's hidden evidence (an opened drawer's inside, the space under a
    #: lifted cover, a lit bulb, a peg's depth, a tipped block, a door swinging) is in view at the
    #: default 128 x 128 resolution (tested in tests/test_maniskill_hiding.py).
    third_camera_eye = (0.35, 0.45, 0.45)
    third_camera_target = (-0.05, 0.0, 0.05)
    third_camera_fov = np.deg2rad(45)
    render_camera_eye = (0.5, 0.5, 0.45)
    render_camera_target = (-0.05, 0.0, 0.05)

    def __init__(self, *args: Any, robot_uids: str = "panda_wristcam", robot_init_qpos_noise: float = ROBOT_QPOS_NOISE, **kwargs: Any):
        if kwargs.get("num_envs", 1) != 1:
            raise ValueError("Memory-Manip-Bench tasks run one environment per process (num_envs=1, sim_backend='physx_cpu'); "
                             "for several, a gymnasium vector env of single envs: camp.maniskill.make_cpu_vector_env(task_id, num_envs)")
        self.robot_init_qpos_noise = robot_init_qpos_noise
        # Rebuild the scene at every reset. PhysX keeps contact and solver caches across resets
        # that no state restore clears, so without this the same seed and actions give different
        # trajectories once the hand presses on a locked door (measured: up to 20 rad/s apart in
        # joint velocity after 60 steps). Rebuilding costs ~0.17 s per reset in state mode.
        kwargs.setdefault("reconfiguration_freq", 1)
        self.episode = None
        self.episode_key = 0
        super().__init__(*args, robot_uids=robot_uids, **kwargs)
        if self.device.type != "cpu":
            raise ValueError("Memory-Manip-Bench tasks need sim_backend='physx_cpu' (per-episode joint limits are CPU-only)")

    # ------------------------------------------------------------------ scene and cameras
    @property
    def _default_sensor_configs(self):
        pose = sapien_utils.look_at(eye=self.third_camera_eye, target=self.third_camera_target)
        return [CameraConfig("third_camera", pose, 128, 128, self.third_camera_fov, 0.01, 10)]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=self.render_camera_eye, target=self.render_camera_target)
        return CameraConfig("render_camera", pose, 384, 384, 1.0, 0.01, 10)

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=list(ROBOT_BASE_POS)))

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(self, robot_init_qpos_noise=0.0)
        self.table_scene.build()
        self._build_task_scene(options)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        # all randomness of an episode from the episode RNG that ManiSkill seeds from reset(seed)
        self.episode_key = int(self._episode_rng.randint(2**31))
        noise, self.episode = self._draw_episode(self.episode_key, options)
        # the table is kinematic; set its pose every episode so the saved state is bit-identical
        # for the same seed (left alone, its quaternion drifts by an ulp after the first episode)
        self.table_scene.table.set_pose(sapien.Pose(p=[-0.12, 0, -0.9196429], q=[np.sqrt(0.5), 0, 0, np.sqrt(0.5)]))
        qpos = ROBOT_HOME_QPOS.copy()
        qpos[:7] += noise
        qpos[7:] = self.HOME_FINGER_QPOS
        self.agent.reset(torch.as_tensor(qpos[None], dtype=torch.float32))
        self.agent.robot.set_pose(sapien.Pose(p=list(ROBOT_BASE_POS)))
        self._reset_progress()
        self._place_task_scene()
        self._apply_hidden()

    def _draw_episode(self, key: int, options: dict | None):
        """The robot's joint noise and the episode (layout + hidden variable) drawn from ``key``."""
        return draw_episode(key, self.definition_sample, self.robot_init_qpos_noise, options)

    def peek_episode(self, options: dict | None):
        """The episode the reset in progress will draw, without consuming the episode RNG.

        For tasks whose hidden variable shapes the scene itself (collision geometry), which is
        built in ``_load_scene`` before ``_initialize_episode`` runs. ``None`` while the env is
        being constructed (no episode RNG yet).
        """
        if getattr(self, "_episode_rng", None) is None:
            return None
        rs = np.random.RandomState()
        rs.set_state(self._episode_rng.get_state())
        return self._draw_episode(int(rs.randint(2**31)), options)[1]

    # ------------------------------------------------------------------ to implement
    def definition_sample(self, rng: np.random.Generator, options: dict):
        """Draw this episode's layout and hidden variable from the task definition."""
        raise NotImplementedError

    def _build_task_scene(self, options: dict) -> None:
        raise NotImplementedError

    def _place_task_scene(self) -> None:
        raise NotImplementedError

    def _apply_hidden(self) -> None:
        """Make the simulator obey the hidden variable (joint limits, ...); default: nothing to do."""

    def _reset_progress(self) -> None:
        """Reset the task-progress bookkeeping; default: no progress state."""

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector()}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = type(self.episode).from_vector(vecs["episode"])

    def visible_state(self) -> np.ndarray:
        """Flat vector of what a camera would show (object poses, joint positions), no hidden variable."""
        raise NotImplementedError

    def _evaluate_np(self) -> dict[str, Any]:
        """``{"success": bool, "fail": bool, ...}`` from the current state."""
        raise NotImplementedError

    def privileged_info(self) -> dict[str, Any]:
        """The hidden variable(s) and task progress, for experts and tests."""
        raise NotImplementedError

    # ------------------------------------------------------------------ state with the hidden variable
    def get_state_dict(self):
        state = super().get_state_dict()
        vecs = {"episode_key": np.array([float(self.episode_key)]), **self._task_vectors()}
        state["task"] = {k: torch.as_tensor(np.asarray(v, dtype=np.float64)[None]) for k, v in vecs.items()}
        return state

    def set_state_dict(self, state: dict, env_idx: torch.Tensor = None):
        state = dict(state)
        task = state.pop("task", None)
        super().set_state_dict(state, env_idx)
        if task is not None:
            vecs = {k: _np(v).reshape(-1) for k, v in task.items()}
            self.episode_key = int(vecs.pop("episode_key", [self.episode_key])[0])
            self._set_task_vectors(vecs)
            self._apply_hidden()

    # ------------------------------------------------------------------ evaluation and observations
    def evaluate(self) -> dict:
        if self.episode is None:  # during BaseEnv construction, before the first episode exists
            return {"success": torch.zeros(1, dtype=torch.bool), "fail": torch.zeros(1, dtype=torch.bool)}
        out = self._evaluate_np()
        res = {}
        for k, v in out.items():
            if isinstance(v, (bool, np.bool_)):
                res[k] = torch.tensor([bool(v)])
            else:
                res[k] = torch.as_tensor(np.asarray(v, dtype=np.float32)).reshape(1, -1).squeeze(-1)
        res.setdefault("fail", torch.zeros(1, dtype=torch.bool))
        return res

    def _get_obs_extra(self, info: dict):
        return dict(
            tcp_pose=self.agent.tcp.pose.raw_pose,
            proprio=torch.as_tensor(self.proprio()[None], dtype=torch.float32),
            visible_state=torch.as_tensor(self.visible_state()[None], dtype=torch.float32),
        )

    def tcp_pose_base(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and quaternion ``(w, x, y, z)`` in the robot base frame."""
        pose = self.agent.tcp.pose
        # the base is translated, not rotated, so only the position changes frame
        return _np(pose.p)[0] - ROBOT_BASE_POS, _np(pose.q)[0]

    def gripper_width(self) -> float:
        """Finger opening in metres (sum of both finger joints)."""
        return float(_np(self.agent.robot.get_qpos())[0, -2:].sum())

    def proprio(self) -> np.ndarray:
        """(7,) TCP position (base frame), TCP XYZ Euler, gripper state (1 open, -1 closed)."""
        p, q = self.tcp_pose_base()
        g = gripper_state_from_width(min(self.gripper_width(), GRIPPER_MAX_WIDTH))
        return np.concatenate([p, quat_to_euler_xyz(q), [g]])

