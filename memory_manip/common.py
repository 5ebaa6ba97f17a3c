"""Simulator-free pieces shared by every Memory-Manip-Bench task definition.

Both 3D bindings (the ManiSkill/SAPIEN tasks and the PyBullet twin) import this module, so it must
not import SAPIEN, ManiSkill or PyBullet: only numpy.

Frames. The world frame has its origin on the table top (z = 0 is the table surface, +x points
away from the robot). The Panda's base sits at :data:`ROBOT_BASE_POS` with the world's
orientation, so a point in the robot base frame (the frame of the ``pd_ee_pose`` action) is the
world point minus :data:`ROBOT_BASE_POS`.

Rotations. End-effector orientations are XYZ Euler angles in ManiSkill's convention (intrinsic
X, then Y, then Z: ``R = Rx(a) @ Ry(b) @ Rz(c)``), the convention its ``pd_ee_pose`` controller
turns into a quaternion. Quaternions are ``(w, x, y, z)`` as in SAPIEN.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

#: Panda base position in the world frame (the table top is z = 0), as in ManiSkill's table scene.
ROBOT_BASE_POS = np.array([-0.615, 0.0, 0.0])

#: The Panda's arm joint configuration at the start of every episode (before noise); the
#: last two entries are the finger joints (metres, 0.04 = open). The TCP then points straight
#: down about 0.2 m above the table, in front of the robot.
ROBOT_HOME_QPOS = np.array([0.0, np.pi / 8, 0.0, -np.pi * 5 / 8, 0.0, np.pi * 3 / 4, np.pi / 4, 0.04, 0.04])

#: Standard deviation (radians) of the Gaussian noise added to the arm joints at reset.
ROBOT_QPOS_NOISE = 0.02

#: Finger opening (sum of both finger joints, metres) of the fully open Panda gripper.
GRIPPER_MAX_WIDTH = 0.08

#: Gripper action values of ManiSkill's Panda gripper controller.
GRIPPER_OPEN = 1.0
GRIPPER_CLOSED = -1.0

#: TCP orientation with the gripper pointing straight down (XYZ Euler, base frame); the third
#: angle (yaw) is set per task.
DOWN = np.array([np.pi, 0.0, 0.0])


def episode_key_from_seed(seed: int) -> int:
    """The episode key a reset with ``seed`` draws, the way ManiSkill does.

    ManiSkill seeds its episode RNG (a legacy ``RandomState``) with the reset seed and the task
    draws the key as its first number; the PyBullet twin draws the same, so that one seed gives
    the same layout and hidden variable in both simulators.
    """
    return int(np.random.RandomState(int(seed)).randint(2**31))


def draw_episode(key: int, sample: Callable[[np.random.Generator, dict], Any], qpos_noise: float,
                 options: dict | None = None) -> tuple[np.ndarray, Any]:
    """The robot's initial joint noise (7,) and the episode (layout + hidden variable) drawn from ``key``.

    ``sample`` is the task definition's ``sample_episode``; every random number of an episode
    comes from this one generator, so an episode is a function of its key and options alone.
    """
    rng = np.random.default_rng(int(key))
    noise = rng.normal(0.0, qpos_noise, 7)
    return noise, sample(rng, options or {})


def world_to_base(p: np.ndarray) -> np.ndarray:
    """World-frame point(s) -> robot-base-frame point(s) (the base is not rotated)."""
    return np.asarray(p, dtype=np.float64) - ROBOT_BASE_POS


def base_to_world(p: np.ndarray) -> np.ndarray:
    """Robot-base-frame point(s) -> world-frame point(s)."""
    return np.asarray(p, dtype=np.float64) + ROBOT_BASE_POS


# ----------------------------------------------------------------------------------- rotations
def euler_xyz_to_matrix(euler: np.ndarray) -> np.ndarray:
    """XYZ Euler angles (intrinsic, ``R = Rx @ Ry @ Rz``) -> rotation matrix, batched over ``...``."""
    e = np.asarray(euler, dtype=np.float64)
    a, b, c = e[..., 0], e[..., 1], e[..., 2]
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    r = np.empty(e.shape[:-1] + (3, 3))
    r[..., 0, 0] = cb * cc
    r[..., 0, 1] = -cb * sc
    r[..., 0, 2] = sb
    r[..., 1, 0] = ca * sc + sa * sb * cc
    r[..., 1, 1] = ca * cc - sa * sb * sc
    r[..., 1, 2] = -sa * cb
    r[..., 2, 0] = sa * sc - ca * sb * cc
    r[..., 2, 1] = sa * cc + ca * sb * sc
    r[..., 2, 2] = ca * cb
    return r


def matrix_to_euler_xyz(r: np.ndarray) -> np.ndarray:
    """Rotation matrix -> XYZ Euler angles, with the first angle in ``[0, 2 pi)``.

    The first angle is wrapped to ``[0, 2 pi)`` instead of ``(-pi, pi]`` because every task holds
    the gripper pointing down, which is a first angle of pi: the usual range would make the
    proprioception jump between +pi and -pi with the smallest wobble of the hand.
    """
    r = np.asarray(r, dtype=np.float64)
    b = np.arcsin(np.clip(r[..., 0, 2], -1.0, 1.0))
    a = np.arctan2(-r[..., 1, 2], r[..., 2, 2])
    c = np.arctan2(-r[..., 0, 1], r[..., 0, 0])
    a = np.mod(a, 2 * np.pi)
    return np.stack([a, b, c], axis=-1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) ``(w, x, y, z)`` -> rotation matrix(es)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def quat_to_euler_xyz(q: np.ndarray) -> np.ndarray:
    """Quaternion(s) ``(w, x, y, z)`` -> XYZ Euler angles (first angle in ``[0, 2 pi)``)."""
    return matrix_to_euler_xyz(quat_to_matrix(q))


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion ``(w, x, y, z)`` of a rotation by ``yaw`` about the world z axis."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def gripper_state_from_width(width: np.ndarray) -> np.ndarray:
    """Finger opening (metres, both fingers) -> gripper state on the action's scale (1 open, -1 closed)."""
    return 2.0 * np.asarray(width, dtype=np.float64) / GRIPPER_MAX_WIDTH - 1.0


# ----------------------------------------------------------------------------------- progress
class TriedCountProgress:
    """``progress()`` of a task that tries its alternatives one by one (drawers, covers, buttons,
    holes, blocks): how many of them the episode has tried so far, i.e. whose status in
    ``self.status`` has left 0 (untouched). An evaluation records its maximum and final value per
    episode (:mod:`camp.evaluation.rollouts`), so a time-out reads as "tried 1 of 3" or "tried
    all 3", which is whether a policy lacked the search or the finish. A rules class sets
    ``PROGRESS_NAME``."""

    PROGRESS_NAME: str
    status: np.ndarray
    #: the task-state entries a policy's memory has to hold (``memory_targets`` of an env)
    MEMORY_KEYS = ("status",)

    def progress(self) -> dict[str, float]:
        """``{PROGRESS_NAME: number of alternatives tried}``; never a policy input."""
        return {self.PROGRESS_NAME: float(np.count_nonzero(self.status))}


# ----------------------------------------------------------------------------------- hiding checks
def index_variable(key: str, n: int) -> tuple[Callable[..., list[dict]], Callable[[Any, int], dict]]:
    """``(hidden_options, target_options)`` of a task whose hidden variable is which of ``n`` alternatives is right.

    ``hidden_options(ep=None)`` gives the reset options for every value (``[{key: 0}, ...]``; the
    layout stays the seed's); ``target_options(ep, k)`` the options under which alternative ``k``
    is the right one. The hiding and evidence checks (:mod:`memory_manip.checks`)
    call them.
    """

    def hidden_options(ep: Any = None) -> list[dict]:
        return [{key: k} for k in range(n)]

    def target_options(ep: Any, k: int) -> dict:
        return {key: int(k)}

    hidden_options.__doc__ = f"Reset options for every value of ``{key}`` (0..{n - 1}; the layout stays the seed's)."
    target_options.__doc__ = f"Reset options under which alternative ``k`` is the right one (``{key}=k``)."
    return hidden_options, target_options


# ----------------------------------------------------------------------------------- waypoints
@dataclass(frozen=True)
class Waypoint:
    """One end-effector target of an expert plan (robot base frame).

    Parameters
    ----------
    pos : (3,) TCP position target in the robot base frame (metres).
    euler : (3,) TCP orientation target, XYZ Euler (radians).
    gripper : gripper command, 1 open and -1 closed.
    speed : the commanded TCP target moves towards ``pos`` by at most this many metres per step.
    tol : the waypoint counts as reached once the measured TCP is within ``tol`` metres of ``pos``.
    max_steps : give up on reaching it after this many steps (a push against a locked door, say)
        and go on with the plan.
    hold : steps to keep commanding this waypoint after reaching it (to let the gripper close).
    label : what this waypoint is for (shown in logs and tests).
    max_lag : guarded move: while the commanded target is more than this many metres ahead of the
        measured TCP (something stops the hand), the target stops advancing, and the waypoint
        ends once ``max_steps`` have passed. This bounds the force of a push against an obstacle
        (a peg on a hole's floor). ``None``: no guard.
    """

    pos: np.ndarray
    euler: np.ndarray
    gripper: float
    speed: float = 0.02
    tol: float = 0.01
    max_steps: int = 80
    hold: int = 0
    label: str = ""
    max_lag: float | None = None


@dataclass
class WaypointFollower:
    """Turns a list of :class:`Waypoint` into absolute end-effector actions, closed loop on the TCP.

    The commanded target moves along straight lines at the waypoint's speed (so the IK of the
    ``pd_ee_pose`` controller only ever sees small steps) and the plan advances once the measured
    TCP has caught up, the waypoint timed out, and its hold time has passed. After the last
    waypoint the follower keeps commanding it.
    """

    plan: Sequence[Waypoint]
    rot_speed: float = 0.15
    index: int = 0
    _cmd_pos: np.ndarray | None = field(default=None, repr=False)
    _cmd_euler: np.ndarray | None = field(default=None, repr=False)
    _steps: int = 0
    _held: int = 0

    @property
    def done(self) -> bool:
        """True once every waypoint has been reached (or timed out) and held."""
        return self.index >= len(self.plan)

    @property
    def current(self) -> Waypoint:
        """The waypoint being worked on (the last one once the plan is done)."""
        return self.plan[min(self.index, len(self.plan) - 1)]

    def act(self, tcp_pos: np.ndarray, tcp_euler: np.ndarray) -> np.ndarray:
        """Next 7-D action ``[x, y, z, rx, ry, rz, gripper]`` given the measured TCP pose (base frame)."""
        tcp_pos = np.asarray(tcp_pos, dtype=np.float64)
        if self._cmd_pos is None:
            self._cmd_pos = tcp_pos.copy()
            self._cmd_euler = np.asarray(tcp_euler, dtype=np.float64).copy()
        wp = self.current
        if not self.done:
            blocked = wp.max_lag is not None and np.linalg.norm(self._cmd_pos - tcp_pos) > wp.max_lag
            if not blocked:
                self._cmd_pos = _move_towards(self._cmd_pos, wp.pos, wp.speed)
            # angles: shortest way round, so a target of -pi and a current of +pi do not spin
            d = np.angle(np.exp(1j * (np.asarray(wp.euler) - self._cmd_euler)))
            self._cmd_euler = self._cmd_euler + np.clip(d, -self.rot_speed, self.rot_speed)
            self._steps += 1
            arrived = np.allclose(self._cmd_pos, wp.pos) and np.allclose(d, 0.0, atol=self.rot_speed)
            if arrived and (np.linalg.norm(tcp_pos - wp.pos) < wp.tol or self._steps >= wp.max_steps):
                self._held += 1
                if self._held > wp.hold:
                    self.index += 1
                    self._steps = 0
                    self._held = 0
            elif blocked and self._steps >= wp.max_steps:
                # a guarded move that felt a stop: this is as far as it goes
                self.index += 1
                self._steps = 0
                self._held = 0
            elif self._steps >= wp.max_steps + 40:
                # unreachable even for the commanded target: move on rather than stall forever
                self.index += 1
                self._steps = 0
                self._held = 0
        return np.concatenate([self._cmd_pos, self._cmd_euler, [wp.gripper]]).astype(np.float32)


def _move_towards(x: np.ndarray, target: np.ndarray, step: float) -> np.ndarray:
    d = np.asarray(target, dtype=np.float64) - x
    n = np.linalg.norm(d)
    if n <= step:
        return np.asarray(target, dtype=np.float64).copy()
    return x + d * (step / n)
