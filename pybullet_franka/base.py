"""The PyBullet binding shared by every task of the twin: world, robot, cameras, Gymnasium interface.

:class:`BulletTaskEnv` is a plain Gymnasium env (numpy, unbatched) with the contract of the
ManiSkill tasks' :class:`~maniskill_tasks.adapter.ManiSkillAdapter` (docs/architecture.md): the
same observation dicts, the same 7-D absolute TCP action in the robot base frame, ``info`` keys,
``ignore_terminations``, ``get_state()``/``set_state()`` with the hidden variable under ``"task"``,
``privileged_info()`` and ``recording_env_info()``. A task subclass mixes in the task's rules
from :mod:`memory_manip` (progress, visible state, success, failure, expert plan)
and builds and places its bodies.

World. The same frame as the ManiSkill tasks: z = 0 is the table top, the Panda's base at
:data:`~memory_manip.common.ROBOT_BASE_POS`; the table is a box of ManiSkill's
table's collision size, the floor a plane 0.92 m below.

Determinism. Every reset rebuilds the world from nothing (``resetSimulation``, ~0.07 s with the
Panda's cached shapes), as the ManiSkill tasks rebuild their scene: no contact cache or solver
warm start survives from one episode into the next, so the same seed and actions give
bit-identical states. ``deterministicOverlappingPairs=1`` makes the broadphase order independent of
memory layout.

Rendering. TinyRenderer, PyBullet's CPU rasterizer: no GPU, no display, no OpenGL context.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import pybullet as pb

from memory_manip.common import (
    ROBOT_HOME_QPOS,
    ROBOT_QPOS_NOISE,
    draw_episode,
    episode_key_from_seed,
)
from pybullet_franka.robot import PandaRobot

OBS_MODES = ("state", "rgb")
#: ManiSkill's physics and control frequencies (Hz); PyBullet steps at a finer 240 Hz (contacts
#: with 4 cm objects need it), 12 substeps per control step
CONTROL_FREQ = 20
SIM_FREQ = 240
#: The constraint solver runs a fixed number of iterations (no early exit on a small residual).
#: With PyBullet's default early exit (residual 1e-7) the iteration count depends on every
#: contact in the world, so where the hidden block lies changed how the other, untouched covers
#: of Uncover-Blocks settled: 5e-5 m and 1e-4 rad apart after 15 steps, and one of them crept
#: on. Run to the end, resting objects settle the same to 1e-9 m; 30 iterations hold a peg
#: pushed onto a hole's floor (20 let it sink into the floor).
SOLVER_ITERATIONS = 30
SOLVER_RESIDUAL_THRESHOLD = 0.0
#: ManiSkill's table collision box (world frame): top at z = 0
TABLE_HALF = (0.6045, 1.209, 0.9196429 / 2)
TABLE_CENTER = (-0.12, 0.0, -0.9196429 / 2)
#: the wrist camera in the ``panda_hand`` frame: ManiSkill's ``panda_wristcam`` camera_link
WRIST_CAM_POS = np.array([0.0465, -0.02, 0.036])
WRIST_CAM_FOV = 90.0
_LIGHT_DIR = (0.4, -0.3, 1.0)


def quat_xyzw_to_wxyz(q: Sequence[float]) -> np.ndarray:
    """PyBullet's ``(x, y, z, w)`` quaternion -> the project's ``(w, x, y, z)``."""
    x, y, z, w = q
    return np.array([w, x, y, z], dtype=np.float64)


def quat_wxyz_to_xyzw(q: Sequence[float]) -> list[float]:
    """The project's ``(w, x, y, z)`` quaternion -> PyBullet's ``(x, y, z, w)``."""
    w, x, y, z = q
    return [float(x), float(y), float(z), float(w)]


def _volume(kind: str, size: Sequence[float]) -> float:
    if kind == "box":
        return 8.0 * size[0] * size[1] * size[2]
    if kind == "cylinder":
        return np.pi * size[0] ** 2 * 2 * size[1]
    return 4.0 / 3.0 * np.pi * size[0] ** 3


def _inertia(kind: str, size: Sequence[float], m: float) -> np.ndarray:
    """Principal moments of one solid part about its own centre (axes of the body frame)."""
    if kind == "box":
        x, y, z = 2 * np.asarray(size, dtype=np.float64)
        return m / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])
    if kind == "cylinder":
        r, h = size[0], 2 * size[1]
        return np.array([m * (3 * r * r + h * h) / 12, m * (3 * r * r + h * h) / 12, m * r * r / 2])
    return np.full(3, 0.4 * m * size[0] ** 2)


class Shapes:
    """Builds rigid bodies from boxes, cylinders and spheres in one PyBullet client.

    A part is ``(kind, size, offset, rgba)`` or ``(kind, size, offset, rgba, collide)`` with
    ``kind`` in ``box`` (size: half extents), ``cylinder`` (size: radius, half length; axis z) or
    ``sphere`` (size: radius), ``offset`` its centre in the body frame, and ``collide=False`` for
    a part that is only seen. A body is one compound collision shape (one rigid body, so its
    saved state is one pose), in maximal coordinates (a ``btRigidBody``, not a one-link
    multibody): contacts among such bodies go to Bullet's rigid-body solver, which is about half
    as costly per step as the multibody one. PyBullet keeps a body's pose at its centre of mass;
    :meth:`pose` and :meth:`set_pose` speak of the body frame the parts were given in, as SAPIEN
    does.
    """

    def __init__(self, client: int):
        self.client = client
        #: body uid -> centre of mass in the body frame
        self.com: dict[int, np.ndarray] = {}

    def body(self, parts: Sequence[tuple], pos: Sequence[float] = (0, 0, 0), density: float = 0.0,
             friction: float = 0.8, mass_properties: tuple | None = None, maximal: bool = True) -> int:
        """A static (``density=0``) or dynamic rigid body made of ``parts``, its frame at ``pos``.

        ``mass_properties``: ``(mass, centre of mass in the body frame, principal moments)``
        instead of what ``density`` gives the solid parts (a task whose bodies must weigh the
        same whatever their hidden collision shape). ``maximal=False`` makes a one-link
        multibody instead of a rigid body, for a body the fingers push into something stiff
        (Probe-Insert's peg): its contacts are then solved with the hand's.
        """
        c = self.client
        parts = [tuple(p) + (True,) * (5 - len(p)) for p in parts]
        solid = [p for p in parts if p[4]]
        kinds = {"box": pb.GEOM_BOX, "cylinder": pb.GEOM_CYLINDER, "sphere": pb.GEOM_SPHERE}

        def arrays(ps):
            return dict(shapeTypes=[kinds[p[0]] for p in ps],
                        halfExtents=[list(p[1]) if p[0] == "box" else [0, 0, 0] for p in ps],
                        radii=[p[1][0] if p[0] != "box" else 0.0 for p in ps],
                        lengths=[2 * p[1][1] if p[0] == "cylinder" else 0.0 for p in ps])

        col = -1
        if solid:
            a = arrays(solid)
            col = pb.createCollisionShapeArray(a["shapeTypes"], radii=a["radii"], halfExtents=a["halfExtents"],
                                               lengths=a["lengths"],
                                               collisionFramePositions=[list(p[2]) for p in solid], physicsClientId=c)
        a = arrays(parts)
        vis = pb.createVisualShapeArray(a["shapeTypes"], radii=a["radii"], halfExtents=a["halfExtents"],
                                        lengths=a["lengths"], visualFramePositions=[list(p[2]) for p in parts],
                                        rgbaColors=[list(p[3]) for p in parts], physicsClientId=c)
        masses = np.array([density * _volume(p[0], p[1]) for p in solid]) if solid else np.zeros(0)
        mass = float(masses.sum())
        com = (masses[:, None] * np.array([p[2] for p in solid])).sum(0) / mass if mass > 0 else np.zeros(3)
        if mass_properties is not None:
            mass, com = float(mass_properties[0]), np.asarray(mass_properties[1], dtype=np.float64)
        uid = pb.createMultiBody(mass, col, vis, basePosition=list(np.asarray(pos, dtype=np.float64) + com),
                                 baseInertialFramePosition=list(com), useMaximalCoordinates=maximal,
                                 physicsClientId=c)
        self.com[uid] = com
        if mass > 0:
            inertia = np.zeros(3)
            for p, m in zip(solid, masses):
                d = np.asarray(p[2], dtype=np.float64) - com
                inertia += _inertia(p[0], p[1], m) + m * (d @ d - d * d)
            if mass_properties is not None:
                inertia = np.asarray(mass_properties[2], dtype=np.float64)
            # the mass again: on a maximal-coordinate body, setting the inertia alone zeroes it
            pb.changeDynamics(uid, -1, mass=mass, localInertiaDiagonal=list(inertia), physicsClientId=c)
        pb.changeDynamics(uid, -1, lateralFriction=friction, physicsClientId=c)
        return uid

    def pose(self, uid: int) -> np.ndarray:
        """(7,) world pose of a body's frame: position and quaternion ``(w, x, y, z)``."""
        p, q = pb.getBasePositionAndOrientation(uid, physicsClientId=self.client)
        rot = np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)
        return np.concatenate([np.asarray(p) - rot @ self.com[uid], quat_xyzw_to_wxyz(q)])

    def set_pose(self, uid: int, pos: Sequence[float], quat_wxyz: Sequence[float] = (1, 0, 0, 0)) -> None:
        """Teleport a body's frame to ``pos`` / ``quat_wxyz``, at rest."""
        q = quat_wxyz_to_xyzw(quat_wxyz)
        rot = np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)
        pb.resetBasePositionAndOrientation(uid, list(np.asarray(pos, dtype=np.float64) + rot @ self.com[uid]), q,
                                           physicsClientId=self.client)
        pb.resetBaseVelocity(uid, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def set_color(self, uid: int, rgba: Sequence[float], part: int = 0) -> None:
        """Recolour one visual part of a body."""
        pb.changeVisualShape(uid, -1, shapeIndex=part, rgbaColor=list(rgba), physicsClientId=self.client)


class BulletTaskEnv(gym.Env):
    """Base class of the twin's tasks (not registered itself).

    Parameters
    ----------
    obs_mode : ``"state"`` (visible state + proprioception) or ``"rgb"`` (two cameras + proprioception).
    render_mode : ``None`` or ``"rgb_array"`` (a 384x384 view).
    ignore_terminations : never terminate, only truncate at the time limit (ManiSkill eval style).
    camera_size : height and width of both cameras in ``rgb`` mode.
    max_episode_steps : override of the task's time limit.
    robot_init_qpos_noise : standard deviation of the arm's initial joint noise (radians).

    Subclasses (after the task's rules mixin) set ``TASK_ID`` and implement ``_build_task_scene``
    (create the bodies, at every reset), ``_place_task_scene`` and optionally ``_apply_hidden``,
    ``_before_substep`` (springs), ``_actor_bodies`` / ``_articulation_bodies`` (what the saved
    state holds) and the rules' measurement accessors.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ}
    TASK_ID: str = ""
    MAX_EPISODE_STEPS: int = 200
    N_SEARCH: int = 0
    HOME_FINGER_QPOS: float = 0.04
    FAILURE_NAME: str | None = None
    #: third-person camera placement (world frame) and vertical field of view (radians); every
    #: task's rules mixin sets its own, the same as the ManiSkill task's
    third_camera_eye: tuple = (0.35, 0.45, 0.45)
    third_camera_target: tuple = (-0.05, 0.0, 0.05)
    third_camera_fov: float = np.deg2rad(45)
    render_camera_eye: tuple = (0.5, 0.5, 0.45)
    render_camera_target: tuple = (-0.05, 0.0, 0.05)

    def __init__(self, obs_mode: str = "state", render_mode: str | None = None, ignore_terminations: bool = False,
                 camera_size: int = 128, max_episode_steps: int | None = None,
                 robot_init_qpos_noise: float = ROBOT_QPOS_NOISE):
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.obs_mode, self.render_mode = obs_mode, render_mode
        self.ignore_terminations = bool(ignore_terminations)
        self.camera_size = int(camera_size)
        self.robot_init_qpos_noise = float(robot_init_qpos_noise)
        self.max_episode_steps = int(max_episode_steps or self.MAX_EPISODE_STEPS)
        self._env_kwargs = dict(obs_mode=obs_mode, ignore_terminations=self.ignore_terminations,
                                camera_size=self.camera_size, robot_init_qpos_noise=self.robot_init_qpos_noise)
        if max_episode_steps is not None:
            self._env_kwargs["max_episode_steps"] = self.max_episode_steps
        self.spec = gym.envs.registration.EnvSpec(
            id=self.TASK_ID, entry_point="pybullet_franka:make_env", max_episode_steps=self.max_episode_steps,
            kwargs=dict(task_id=self.TASK_ID, render_mode=render_mode, **self._env_kwargs))
        self.client = pb.connect(pb.DIRECT)
        self.shapes = Shapes(self.client)
        self.episode = None
        self.episode_key = 0
        self.elapsed_steps = 0
        self._main_rng = np.random.RandomState()
        self.action_space = gym.spaces.Box(
            low=np.array([-2, -2, -2, -2 * np.pi, -2 * np.pi, -2 * np.pi, -1], dtype=np.float32),
            high=np.array([2, 2, 2, 2 * np.pi, 2 * np.pi, 2 * np.pi, 1], dtype=np.float32), dtype=np.float32)
        # the first episode fixes the observation layout
        self._rebuild(episode_key_from_seed(0), {})
        spaces: dict[str, gym.Space] = {}
        if obs_mode == "state":
            spaces["state"] = gym.spaces.Box(-np.inf, np.inf, (int(self.visible_state().shape[0]),), np.float32)
        else:
            for key in ("third_rgb", "wrist_rgb"):
                spaces[key] = gym.spaces.Box(0, 255, (self.camera_size, self.camera_size, 3), np.uint8)
        spaces["proprio"] = gym.spaces.Box(-np.inf, np.inf, (7,), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    # ------------------------------------------------------------------ to implement
    def _build_task_scene(self) -> None:
        raise NotImplementedError

    def _place_task_scene(self) -> None:
        raise NotImplementedError

    def _apply_hidden(self) -> None:
        """Make the simulator obey the hidden variable; default: nothing to do."""

    def _reset_progress(self) -> None:
        """Reset the task-progress bookkeeping; default: no progress state."""

    def _after_control_step(self) -> None:
        """Advance the task progress after a control step; default: none."""

    def _before_substep(self) -> None:
        """Apply forces before each physics substep (springs); default: none."""

    def _actor_bodies(self) -> dict[str, int]:
        """Free (or movable) rigid bodies whose pose and velocity the saved state holds."""
        return {}

    def _articulation_bodies(self) -> dict[str, int]:
        """Bodies with joints (besides the robot) whose joint state the saved state holds."""
        return {}

    def definition_sample(self, rng: np.random.Generator, options: dict):
        raise NotImplementedError

    def visible_state(self) -> np.ndarray:
        raise NotImplementedError

    def _evaluate_np(self) -> dict[str, Any]:
        raise NotImplementedError

    def privileged_info(self) -> dict[str, Any]:
        """The hidden variable(s) and task progress (for experts and tests; never for policies)."""
        raise NotImplementedError

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector()}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = type(self.episode).from_vector(vecs["episode"])

    # ------------------------------------------------------------------ world
    def _rebuild(self, key: int, options: dict) -> None:
        c = self.client
        self.episode_key = int(key)
        noise, self.episode = draw_episode(key, self.definition_sample, self.robot_init_qpos_noise, options)
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=1.0 / SIM_FREQ, numSolverIterations=SOLVER_ITERATIONS,
                                     solverResidualThreshold=SOLVER_RESIDUAL_THRESHOLD,
                                     deterministicOverlappingPairs=1, physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        pb.createMultiBody(0, plane, basePosition=[0, 0, -2 * TABLE_HALF[2]], physicsClientId=c)
        self.shapes = Shapes(c)
        self.table = self.shapes.body([("box", TABLE_HALF, (0, 0, 0), (0.82, 0.72, 0.58, 1))], pos=TABLE_CENTER)
        self.robot = PandaRobot(c)
        qpos = ROBOT_HOME_QPOS.copy()
        qpos[:7] += noise
        qpos[7:] = self.HOME_FINGER_QPOS
        self.robot.reset(qpos)
        self._build_task_scene()
        self._reset_progress()
        self._place_task_scene()
        self._apply_hidden()
        self.elapsed_steps = 0

    def _step_physics(self) -> None:
        for _ in range(SIM_FREQ // CONTROL_FREQ):
            self.robot.before_substep()
            self._before_substep()
            pb.stepSimulation(physicsClientId=self.client)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._main_rng = np.random.RandomState(int(seed))
            key = episode_key_from_seed(seed)
        else:
            key = int(self._main_rng.randint(2**31))
        self._rebuild(key, dict(options or {}))
        return self._obs(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        self.robot.apply_action(action)
        self._step_physics()
        self._after_control_step()
        self.elapsed_steps += 1
        info = self._info()
        terminated = False
        if not self.ignore_terminations:
            terminated = bool(info["is_success"] or info["failure"] is not None)
        truncated = self.elapsed_steps >= self.max_episode_steps
        return self._obs(), float(info["is_success"]), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            raise RuntimeError("render() needs the env made with render_mode='rgb_array'")
        return self._camera(self.render_camera_eye, self.render_camera_target, (0, 0, 1), 60.0, 384)

    def close(self):
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    # ------------------------------------------------------------------ observations
    def proprio(self) -> np.ndarray:
        """(7,) TCP position (base frame), TCP XYZ Euler, gripper state (1 open, -1 closed)."""
        return self.robot.proprio()

    def gripper_width(self) -> float:
        """Finger opening in metres (sum of both finger joints)."""
        return self.robot.gripper_width()

    def tcp_pose_base(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and quaternion ``(w, x, y, z)`` in the robot base frame."""
        return self.robot.tcp_pose_base()

    def _camera(self, eye, target, up, fov: float, size: int) -> np.ndarray:
        c = self.client
        view = pb.computeViewMatrix(list(map(float, eye)), list(map(float, target)), list(map(float, up)),
                                    physicsClientId=c)
        proj = pb.computeProjectionMatrixFOV(fov, 1.0, 0.01, 10.0, physicsClientId=c)
        _, _, rgba, _, _ = pb.getCameraImage(size, size, view, proj, lightDirection=_LIGHT_DIR, shadow=0,
                                             renderer=pb.ER_TINY_RENDERER, physicsClientId=c)
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[..., :3].copy()

    def wrist_rgb(self) -> np.ndarray:
        """The wrist camera's image (ManiSkill's ``panda_wristcam`` mount: looking along the fingers)."""
        pos, rot = self.robot.hand_pose_world()
        eye = pos + rot @ WRIST_CAM_POS
        return self._camera(eye, eye + rot[:, 2], rot[:, 0], WRIST_CAM_FOV, self.camera_size)

    def third_rgb(self) -> np.ndarray:
        """The fixed third-person camera's image."""
        return self._camera(self.third_camera_eye, self.third_camera_target, (0, 0, 1),
                            float(np.rad2deg(self.third_camera_fov)), self.camera_size)

    def render_cameras(self) -> dict[str, np.ndarray]:
        """The two observation cameras' RGB images now, ``{"third_rgb", "wrist_rgb"}``, in any ``obs_mode``.

        The same pictures an ``obs_mode="rgb"`` env returns in its observation, rendered on demand
        (the hiding and evidence checks of :mod:`memory_manip.checks` use it on state-mode envs).
        """
        return {"third_rgb": self.third_rgb(), "wrist_rgb": self.wrist_rgb()}

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current simulator state (what ``step`` would return), e.g. after :meth:`set_state`."""
        return self._obs()

    def _obs(self) -> dict[str, np.ndarray]:
        proprio = self.proprio().astype(np.float32)
        if self.obs_mode == "state":
            return {"state": self.visible_state().astype(np.float32), "proprio": proprio}
        return {"third_rgb": self.third_rgb(), "wrist_rgb": self.wrist_rgb(), "proprio": proprio}

    def _info(self) -> dict[str, Any]:
        ev = self._evaluate_np()
        success, fail = bool(ev["success"]), bool(ev.get("fail", False))
        return {"is_success": success, "success": success,
                "failure": (self.FAILURE_NAME or "fail") if fail else None,
                "elapsed_steps": int(self.elapsed_steps)}

    # ------------------------------------------------------------------ saved state
    def _body_state(self, uid: int) -> np.ndarray:
        c = self.client
        p, q = pb.getBasePositionAndOrientation(uid, physicsClientId=c)
        v, w = pb.getBaseVelocity(uid, physicsClientId=c)
        return np.concatenate([p, quat_xyzw_to_wxyz(q), v, w])

    def _set_body_state(self, uid: int, s: np.ndarray) -> None:
        c = self.client
        s = np.asarray(s, dtype=np.float64)
        pb.resetBasePositionAndOrientation(uid, list(s[:3]), quat_wxyz_to_xyzw(s[3:7]), physicsClientId=c)
        pb.resetBaseVelocity(uid, list(s[7:10]), list(s[10:13]), physicsClientId=c)

    def _joint_indices(self, uid: int) -> list[int]:
        c = self.client
        return [j for j in range(pb.getNumJoints(uid, physicsClientId=c))
                if pb.getJointInfo(uid, j, physicsClientId=c)[2] != pb.JOINT_FIXED]

    def get_state(self) -> dict:
        """Full simulator state: ``actors`` (pose wxyz + velocities, 13 each), ``articulations``
        (root pose and velocity, then joint positions and velocities) and ``task`` (the hidden
        variable and task progress), every leaf a 1-D float64 array (ManiSkill's layout)."""
        c = self.client
        arts = {}
        for name, uid in {"panda": self.robot.uid, **self._articulation_bodies()}.items():
            js = pb.getJointStates(uid, self._joint_indices(uid), physicsClientId=c)
            arts[name] = np.concatenate([self._body_state(uid), [s[0] for s in js], [s[1] for s in js]])
        actors = {name: self._body_state(uid) for name, uid in self._actor_bodies().items()}
        task = {"episode_key": np.array([float(self.episode_key)]), "elapsed_steps": np.array([float(self.elapsed_steps)])}
        task.update({k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in self._task_vectors().items()})
        return {"actors": actors, "articulations": arts, "task": task}

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (or one step of a recorded ``env_states`` group).

        The world is the one built at the last reset: restore a recorded state after resetting
        with that episode's seed and options (what replay does). Contact caches are not part of
        the state, so a run continued from a restored state agrees with the uninterrupted one to
        solver precision, not bit for bit; replays from the seed are bit-exact.
        """
        c = self.client
        task = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in state.get("task", {}).items()}
        if task:
            self.episode_key = int(task.pop("episode_key", [self.episode_key])[0])
            self.elapsed_steps = int(task.pop("elapsed_steps", [self.elapsed_steps])[0])
            self._set_task_vectors(task)
        for name, uid in {"panda": self.robot.uid, **self._articulation_bodies()}.items():
            s = np.asarray(state["articulations"][name], dtype=np.float64)
            joints = self._joint_indices(uid)
            n = len(joints)
            self._set_body_state(uid, s[:13])
            for j, q, v in zip(joints, s[13:13 + n], s[13 + n:13 + 2 * n]):
                pb.resetJointState(uid, j, float(q), float(v), physicsClientId=c)
        for name, uid in self._actor_bodies().items():
            self._set_body_state(uid, state["actors"][name])
        self._place_after_restore()
        self._apply_hidden()

    def _place_after_restore(self) -> None:
        """Re-place what the hidden variable and the episode decide after a restore; default: the static scene."""

    def recording_env_info(self) -> dict:
        """``env_info`` for a trajectory .json: id, constructor keywords and time limit."""
        return {"env_id": self.TASK_ID, "env_kwargs": dict(self._env_kwargs), "max_episode_steps": self.max_episode_steps}

    @property
    def control_mode(self) -> str:
        """The action semantics, named as ManiSkill's controller with the same meaning."""
        return "pd_ee_pose"

    @property
    def control_freq(self) -> int:
        """Actions per simulated second."""
        return CONTROL_FREQ


def urdf_file(text: str) -> str:
    """Path of a URDF with this text in the temporary directory (written once, named by its hash).

    PyBullet takes joint limits only from URDF files, so articulated task objects are written as
    small URDFs.
    """
    import hashlib
    import tempfile
    from pathlib import Path

    out = Path(tempfile.gettempdir()) / f"camp_bullet_{hashlib.sha1(text.encode()).hexdigest()[:16]}.urdf"
    if not out.exists():
        tmp = out.with_suffix(f".{np.random.randint(1 << 30)}.tmp")
        tmp.write_text(text)
        tmp.replace(out)  # atomic, so parallel workers never read half a file
    return str(out)


def _geometry_xml(kind: str, size: Sequence[float]) -> str:
    if kind == "box":
        return f'<box size="{2 * size[0]} {2 * size[1]} {2 * size[2]}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{size[0]}" length="{2 * size[1]}"/>'
    return f'<sphere radius="{size[0]}"/>'


def _link_xml(name: str, parts: Sequence[tuple], density: float) -> str:
    """One URDF link of ``parts`` (as :class:`Shapes` takes them), its mass and inertia from ``density``."""
    parts = [tuple(p) + (True,) * (5 - len(p)) for p in parts]
    solid = [p for p in parts if p[4]]
    masses = np.array([density * _volume(p[0], p[1]) for p in solid]) if solid else np.zeros(0)
    mass = float(masses.sum())
    com = (masses[:, None] * np.array([p[2] for p in solid])).sum(0) / mass if mass > 0 else np.zeros(3)
    inertia = np.zeros(3)
    for p, m in zip(solid, masses):
        d = np.asarray(p[2], dtype=np.float64) - com
        inertia += _inertia(p[0], p[1], m) + m * (d @ d - d * d)
    xml = [f'<link name="{name}"><inertial><origin xyz="{com[0]} {com[1]} {com[2]}"/><mass value="{mass}"/>'
           f'<inertia ixx="{inertia[0]}" iyy="{inertia[1]}" izz="{inertia[2]}" ixy="0" ixz="0" iyz="0"/></inertial>']
    for i, (kind, size, centre, rgba, collide) in enumerate(parts):
        origin = f'<origin xyz="{centre[0]} {centre[1]} {centre[2]}"/>'
        geom = f"<geometry>{_geometry_xml(kind, size)}</geometry>"
        xml.append(f'<visual>{origin}{geom}<material name="{name}_{i}"><color rgba="{" ".join(map(str, rgba))}"/>'
                   f'</material></visual>')
        if collide:
            xml.append(f"<collision>{origin}{geom}</collision>")
    xml.append("</link>")
    return "".join(xml)


def articulation_urdf(name: str, base_parts: Sequence[tuple], links: Sequence[dict], density: float = 1000.0) -> str:
    """The URDF text of a fixed-base articulation built from :class:`Shapes`-style parts.

    Parameters
    ----------
    name : the robot name.
    base_parts : the static base link's parts (massless: the articulation is loaded with a fixed base).
    links : one dict per moving link, each a child of the base: ``name``, ``parts``, ``type``
        (``"prismatic"`` or ``"revolute"``), ``axis`` (in the base frame), ``origin`` (the joint's
        position in the base frame; the link frame has the base's axes at joint position 0) and
        ``limits`` ``(lower, upper)``.
    density : kg/m^3 of the moving links' solid parts (1000, SAPIEN's default, as in the ManiSkill tasks).
    """
    xml = [f'<?xml version="1.0"?><robot name="{name}">', _link_xml("base", base_parts, 0.0)]
    for link in links:
        ox, oy, oz = link["origin"]
        ax, ay, az = link["axis"]
        lo, hi = link["limits"]
        xml.append(_link_xml(link["name"], link["parts"], density))
        xml.append(f'<joint name="{link["name"]}_joint" type="{link["type"]}"><parent link="base"/>'
                   f'<child link="{link["name"]}"/><origin xyz="{ox} {oy} {oz}"/><axis xyz="{ax} {ay} {az}"/>'
                   f'<limit lower="{lo}" upper="{hi}" effort="1000" velocity="10"/></joint>')
    xml.append("</robot>")
    return "".join(xml)


def brake_joints(client: int, uid: int, joints: Sequence[int], friction: float, damping: float) -> None:
    """Joint friction and viscous damping (SAPIEN's joint ``friction`` and ``damping``) for one substep.

    A velocity motor towards rest whose force is capped at ``friction + damping * |velocity|``:
    the constraint solver applies it implicitly, so it stays stable where an explicit damping
    torque on a light door (inertia ~1e-3 kg m^2) would not at 240 Hz.
    """
    st = pb.getJointStates(uid, list(joints), physicsClientId=client)
    forces = [friction + damping * abs(v[1]) for v in st]
    pb.setJointMotorControlArray(uid, list(joints), pb.VELOCITY_CONTROL, targetVelocities=[0.0] * len(forces),
                                 forces=forces, physicsClientId=client)
