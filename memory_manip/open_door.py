"""Open-Door, simulator-free: layout, randomization, hidden variable, success and expert plan.

Three identical doors stand side by side in front of the robot, each hinged on a vertical post
at its +y edge and opening outwards, towards the robot. A horizontal handle bar on stand-offs
sits on each door's front face near its free edge. Only one door is unlocked; the other two
have their hinge locked and do not move at all. A door can only open towards the robot (it
rests against its stop at angle 0), so it opens by pulling, and its handle is the only thing on
it to pull: the expert hooks its closed fingers behind the handle bar and pulls. The pull on a
locked door is a guarded move: the handle does not give, the commanded target stops running
ahead of the hand, and after a short while the expert lets go, lifts its hand out of the handle
and returns home. The pull on the unlocked door swings it open along its arc, the hand turning
with the bar. A short-horizon task with little memory demand (the paper's control case): at
most three attempts.

"Open" (success): the unlocked door's hinge angle is at least :data:`OPEN_ANGLE` (0.5 rad,
29 degrees; its free edge has swung ~5 cm towards the robot).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from memory_manip.common import index_variable, DOWN, GRIPPER_CLOSED, Waypoint, base_to_world, world_to_base

N_DOORS = 3
DOOR_WIDTH = 0.11  # along y
DOOR_HEIGHT = 0.14
DOOR_THICKNESS = 0.012
DOOR_PITCH = 0.135  # centre-to-centre distance along y
POST_RADIUS = 0.008
DOOR_GAP = 0.004  # the door's lower edge floats this far above the table (no table friction)
MAX_ANGLE = 1.4  # an unlocked door opens up to this angle (radians, towards the robot)
OPEN_ANGLE = 0.5  # success: the unlocked door is open at least this far (radians)
FRONT_X = 0.07  # nominal world x of the doors' front faces (clear of the hand at home)
JITTER = 0.02  # half-range of the uniform jitter of the row's position (x and y)
MAX_EPISODE_STEPS = 200

#: The handle: a horizontal bar (along the door's width) held off the front face by two posts.
HANDLE_FROM_HINGE = 0.075  # bar centre's distance from the hinge axis, along the door
HANDLE_Z = DOOR_GAP + DOOR_HEIGHT - 0.036  # bar centre height above the table
HANDLE_STANDOFF = 0.045  # bar centre in front of the door's front face
HANDLE_HALF = (0.006, 0.03, 0.006)  # half sizes of the bar (across the door, along it, vertical)
HANDLE_POST_HALF_Y = 0.0025  # the posts at the bar's two ends are 5 mm thick
#: The gap between the door's front face and the bar's inner face, where the fingers hook in.
HOOK_GAP = HANDLE_STANDOFF - HANDLE_HALF[0]
FINGER_HALF = 0.011  # half thickness of the closed fingers across the bar (yaw 0)
#: The fingers come down 4 mm in front of the bar's inner face, so a pull meets the bar at once
#: (no free travel that a pull on a locked door could mistake for the door giving way).
HOOK_CLEARANCE = 0.004

#: The gripper stays closed for the whole episode (the robot starts with it closed): the closed
#: fingers are the hook, and the gripper state at home is the same before and after a pull.
GRIPPER = GRIPPER_CLOSED
HOME_FINGER_QPOS = 0.0
#: Home TCP position (base frame), where the expert starts and returns after a failed attempt.
HOME_POS = np.array([0.615, 0.0, 0.17])
HOME_EULER = DOWN.copy()
#: TCP height while hooked: the fingers cover the bar, the hand's body passes above the doors.
HOOK_TCP_Z = HANDLE_Z + 0.004
APPROACH_DZ = 0.06  # the hand comes down into the handle from this far above
PULL_ANGLE = 0.3  # the first pull (the same on every door) aims at this angle
SWING_ANGLES = (0.45, 0.6, 0.75, 0.85)  # then the unlocked door is swung open along these
PULL_SPEED = 0.004  # metres per step of the guarded pull
PULL_MAX_LAG = 0.006  # a locked handle stops the guarded pull once the target is 6 mm ahead
PULL_STEPS = 25  # ... and the expert gives up on it after this many steps


@dataclass(frozen=True)
class OpenDoorEpisode:
    """One episode's layout and hidden variable.

    Attributes
    ----------
    front_x, center_y : world position of the row of doors (visible).
    unlocked : index (0, 1, 2 from -y to +y) of the one door that opens (hidden).
    """

    front_x: float
    center_y: float
    unlocked: int

    def to_vector(self) -> np.ndarray:
        """Flat float vector for the simulator's saved state."""
        return np.array([self.front_x, self.center_y, float(self.unlocked)])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "OpenDoorEpisode":
        """Inverse of :meth:`to_vector`."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        return cls(float(v[0]), float(v[1]), int(round(v[2])))


def sample_episode(rng: np.random.Generator, options: dict | None = None) -> OpenDoorEpisode:
    """Draw a layout and the unlocked door; ``options["unlocked"]`` fixes the hidden variable."""
    options = options or {}
    front_x = FRONT_X + rng.uniform(-JITTER, JITTER)
    center_y = rng.uniform(-JITTER, JITTER)
    unlocked = int(rng.integers(N_DOORS))
    if options.get("unlocked") is not None:
        unlocked = int(options["unlocked"])
        if not 0 <= unlocked < N_DOORS:
            raise ValueError(f"options['unlocked'] must be in 0..{N_DOORS - 1}, got {unlocked}")
    return OpenDoorEpisode(front_x, center_y, unlocked)


def door_center_y(ep: OpenDoorEpisode, k: int) -> float:
    """World y of door ``k``'s centre."""
    return ep.center_y + (k - (N_DOORS - 1) / 2) * DOOR_PITCH


def hinge_position(ep: OpenDoorEpisode, k: int) -> np.ndarray:
    """World position of door ``k``'s hinge axis at table height."""
    return np.array([ep.front_x + DOOR_THICKNESS / 2, door_center_y(ep, k) + DOOR_WIDTH / 2, DOOR_GAP])


def door_point(ep: OpenDoorEpisode, k: int, local_xy: np.ndarray, angle: float) -> np.ndarray:
    """World xy of a point fixed to door ``k`` when the door is open by ``angle``.

    ``local_xy`` is the point's offset from the hinge axis with the door closed (world axes). A
    door opening towards the robot turns clockwise seen from above (about -z).
    """
    c, s = np.cos(angle), np.sin(angle)
    x, y = np.asarray(local_xy, dtype=np.float64)
    return hinge_position(ep, k)[:2] + np.array([c * x + s * y, -s * x + c * y])


def hook_position(ep: OpenDoorEpisode, k: int, angle: float = 0.0) -> np.ndarray:
    """World TCP position hooked into door ``k``'s handle (fingers just inside the bar) at ``angle``."""
    local = np.array([-DOOR_THICKNESS / 2 - HOOK_GAP + FINGER_HALF + HOOK_CLEARANCE, -HANDLE_FROM_HINGE])
    return np.array([*door_point(ep, k, local, angle), HOOK_TCP_Z])


#: the hinges: joint friction (N m) and damping (N m s/rad), as SAPIEN takes them
HINGE_FRICTION = 0.05
HINGE_DAMPING = 0.5


def hinge_offset(k: int) -> np.ndarray:
    """Door ``k``'s hinge axis in the row's frame (origin on the table at the doors' front faces,
    in the middle of the row; +x away from the robot)."""
    return np.array([DOOR_THICKNESS / 2, (k - (N_DOORS - 1) / 2) * DOOR_PITCH + DOOR_WIDTH / 2, DOOR_GAP])


def post_cylinders() -> list[tuple[tuple, float, float]]:
    """The fixed hinge posts ``(centre, radius, half height)`` in the row's frame (vertical cylinders)."""
    h = DOOR_HEIGHT + DOOR_GAP
    return [((DOOR_THICKNESS / 2, float(hinge_offset(k)[1]) + POST_RADIUS, h / 2), POST_RADIUS, h / 2)
            for k in range(N_DOORS)]


def door_boxes() -> list[tuple[tuple, tuple, str]]:
    """One door's boxes ``(centre, half size, part)`` in its hinge frame, ``part`` ``"door"`` or ``"handle"``.

    The hinge frame sits on the hinge axis at :func:`hinge_offset`, with the world's axes while
    the door is closed; the door turns about -z (its free edge towards the robot) by its angle.
    The panel (1 mm short of the next post), then the handle's bar and its two posts.
    """
    boxes = [((0.0, -DOOR_WIDTH / 2, DOOR_HEIGHT / 2), (DOOR_THICKNESS / 2, DOOR_WIDTH / 2 - 0.001, DOOR_HEIGHT / 2),
              "door")]
    bar_x, bar_z = -DOOR_THICKNESS / 2 - HANDLE_STANDOFF, HANDLE_Z - DOOR_GAP
    boxes.append(((bar_x, -HANDLE_FROM_HINGE, bar_z), HANDLE_HALF, "handle"))
    for side in (-1, 1):
        y = -HANDLE_FROM_HINGE + side * (HANDLE_HALF[1] - HANDLE_POST_HALF_Y)
        boxes.append(((-DOOR_THICKNESS / 2 - HOOK_GAP / 2, y, bar_z), (HOOK_GAP / 2, HANDLE_POST_HALF_Y, HANDLE_HALF[2]),
                      "handle"))
    return boxes


def door_limits(ep: OpenDoorEpisode) -> np.ndarray:
    """(N_DOORS, 2) hinge limits: ``[0, MAX_ANGLE]`` for the unlocked door, ``[0, 0]`` for the others."""
    lim = np.zeros((N_DOORS, 2))
    lim[ep.unlocked, 1] = MAX_ANGLE
    return lim


def is_success(door_angles: np.ndarray, ep: OpenDoorEpisode) -> bool:
    """The unlocked door is open by at least :data:`OPEN_ANGLE`."""
    return bool(np.asarray(door_angles)[ep.unlocked] >= OPEN_ANGLE)


def measure_progress(door_angles: np.ndarray, ep: OpenDoorEpisode) -> dict[str, float]:
    """``door_opening``: the unlocked door's angle as a fraction of the success angle, clipped to
    [0, 1] (the locked doors cannot move): its maximum over an episode tells a policy that never
    opened the right door from one that opened it part way."""
    return {"door_opening": float(np.clip(np.asarray(door_angles)[ep.unlocked] / OPEN_ANGLE, 0.0, 1.0))}


#: the hand is in door k's handle while its TCP is within this distance (xy, metres) of
#: :func:`hook_position` at the door's current angle, and within :data:`IN_HANDLE_DZ` of its
#: height: the hooked fingers fill the 39 mm gap behind the 60 mm bar, the approach starts 60 mm
#: above it, and the doors' handles are 135 mm apart
IN_HANDLE_RADIUS = 0.02
IN_HANDLE_DZ = 0.02


def in_handles(tcp_world: np.ndarray, door_angles: np.ndarray, ep: OpenDoorEpisode) -> np.ndarray:
    """(N_DOORS,) bool: whether the TCP (world frame) is in each door's handle."""
    tcp = np.asarray(tcp_world)
    hooks = np.array([hook_position(ep, k, a) for k, a in enumerate(door_angles)])
    return ((np.linalg.norm(hooks[:, :2] - tcp[:2], axis=1) <= IN_HANDLE_RADIUS)
            & (np.abs(hooks[:, 2] - tcp[2]) <= IN_HANDLE_DZ))


def update_handle_visits(visits: np.ndarray, inside: np.ndarray, now_inside: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Count the hand's entries into each handle: ``(visits, inside)`` after one step, where a
    step that finds the hand in a handle it was not in (bool arrays of :func:`in_handles`) adds
    one visit to that door."""
    return visits + (now_inside & ~inside), now_inside


def measure_handle_visits(visits: np.ndarray, ep: OpenDoorEpisode) -> dict[str, float]:
    """``locked_tried``: how many of the locked doors' handles the hand has been in, and
    ``locked_rehooks``: how often it came back into a locked handle it had already pulled (the
    memory failure of this task: a locked door looks the same before and after its pull)."""
    locked = np.asarray(visits)[np.arange(N_DOORS) != ep.unlocked]
    return {"locked_tried": float(np.count_nonzero(locked)),
            "locked_rehooks": float(np.clip(locked - 1, 0, None).sum())}


def _hook_euler(angle: float) -> np.ndarray:
    # XYZ Euler (pi, 0, c) is the hand pointing down turned by -c about the world z axis: a
    # third angle of +angle turns the fingers with the door (which turns by -angle)
    return DOWN + np.array([0.0, 0.0, angle])


def expert_plan(ep: OpenDoorEpisode, order: np.ndarray) -> list[Waypoint]:
    """Waypoints (base frame) that pull the doors' handles in ``order`` until the unlocked one opens.

    Every attempt begins the same way: down into the handle, then a guarded pull towards the
    robot. A locked handle does not give: the pull times out, the hand moves back off the bar,
    lifts out of the handle and returns home. The unlocked door follows the first pull and the
    hand swings it open along its arc.
    """
    plan: list[Waypoint] = []
    g = GRIPPER
    for k in order:
        k = int(k)
        hook = world_to_base(hook_position(ep, k))
        plan += [
            Waypoint(hook + [0, 0, APPROACH_DZ], HOME_EULER, g, tol=0.01, label=f"above handle {k}"),
            Waypoint(hook, HOME_EULER, g, speed=0.01, tol=0.006, label=f"hook handle {k}"),
            Waypoint(world_to_base(hook_position(ep, k, PULL_ANGLE)), _hook_euler(PULL_ANGLE), g, speed=PULL_SPEED,
                     tol=0.004, max_steps=PULL_STEPS, max_lag=PULL_MAX_LAG, label=f"pull handle {k}"),
        ]
        if k == ep.unlocked:
            plan += [Waypoint(world_to_base(hook_position(ep, k, a)), _hook_euler(a), g, speed=0.008, tol=0.008,
                              max_steps=30, label=f"swing door {k} open") for a in SWING_ANGLES]
            break
        plan += [
            Waypoint(hook, HOME_EULER, g, speed=0.006, tol=0.006, max_steps=15, label=f"let go of handle {k}"),
            Waypoint(hook + [0, 0, APPROACH_DZ], HOME_EULER, g, speed=0.012, tol=0.01, label=f"lift out of handle {k}"),
            Waypoint(HOME_POS, HOME_EULER, g, tol=0.015, label="home"),
        ]
    return plan


class OpenDoorRules:
    """The task's rules on top of a simulator binding, shared by the ManiSkill task and the PyBullet twin.

    A binding mixes this class in before its simulator base class, provides ``door_angles()``
    ((3,) hinge angles, radians, 0 = closed), ``tcp_pose_base()`` (its simulator base's) and
    ``self.episode``, and locks the hinges by :func:`door_limits` in its ``_apply_hidden``.
    """

    N_SEARCH = N_DOORS
    HOME_FINGER_QPOS = HOME_FINGER_QPOS
    MAX_EPISODE_STEPS = MAX_EPISODE_STEPS
    #: the task-state entries a policy's memory has to hold (``memory_targets`` of an env)
    MEMORY_KEYS = ("handle_visits",)
    #: third-person camera (world frame) and its vertical field of view, the same in both simulators
    third_camera_eye = (0.3, -0.3, 0.6)
    third_camera_target = (0.0, 0.0, 0.05)
    third_camera_fov = np.deg2rad(45)
    episode: OpenDoorEpisode

    def door_angles(self) -> np.ndarray:  # pragma: no cover - provided by the simulator binding
        raise NotImplementedError

    def definition_sample(self, rng: np.random.Generator, options: dict) -> OpenDoorEpisode:
        return sample_episode(rng, options)

    def _reset_progress(self) -> None:
        self.handle_visits = np.zeros(N_DOORS, dtype=np.int64)
        self.in_handle = np.zeros(N_DOORS, dtype=bool)

    def _after_control_step(self) -> None:
        now = in_handles(base_to_world(self.tcp_pose_base()[0]), self.door_angles(), self.episode)
        self.handle_visits, self.in_handle = update_handle_visits(self.handle_visits, self.in_handle, now)

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector(), "handle_visits": self.handle_visits.astype(np.float64),
                "in_handle": self.in_handle.astype(np.float64)}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = OpenDoorEpisode.from_vector(vecs["episode"])
        # a state saved before the visits were kept restores with none counted
        self.handle_visits = np.round(vecs.get("handle_visits", np.zeros(N_DOORS))).astype(np.int64)
        self.in_handle = np.asarray(vecs.get("in_handle", np.zeros(N_DOORS))) > 0.5

    def visible_state(self) -> np.ndarray:
        """The doors' hinge angles (3) and the row's xy (2)."""
        ep = self.episode
        return np.concatenate([self.door_angles(), [ep.front_x, ep.center_y]])

    def _evaluate_np(self) -> dict[str, Any]:
        return {"success": is_success(self.door_angles(), self.episode), "fail": False}

    def progress(self) -> dict[str, float]:
        """:func:`measure_progress` of the doors' current angles and :func:`measure_handle_visits`
        of the hand's visits to the handles; never a policy input."""
        return {**measure_progress(self.door_angles(), self.episode),
                **measure_handle_visits(self.handle_visits, self.episode)}

    def expert_plan(self, order: np.ndarray) -> list[Waypoint]:
        """The waypoint plan for this episode and search ``order``."""
        return expert_plan(self.episode, order)

    def privileged_info(self) -> dict[str, Any]:
        return {"unlocked": self.episode.unlocked, "handle_visits": self.handle_visits.tolist()}


# ----------------------------------------------------------------------------- hiding and evidence
#: the reset option that sets the hidden variable
HIDDEN_KEY = "unlocked"
#: the hiding check is made at reset (``None``), not at a later stage of the expert's plan
HIDING_STAGE = None
#: the expert waypoint (label prefix) at whose end an attempt's outcome is in view: a handle is
#: pulled: the door swings, or does not move
EVIDENCE_WAYPOINT = "pull handle"

hidden_options, target_options = index_variable(HIDDEN_KEY, N_DOORS)
