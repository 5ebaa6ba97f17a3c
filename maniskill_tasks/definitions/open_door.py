"""Open-Door, simulator-free: layout, randomization, hidden variable, success and expert plan.

Three identical doors stand side by side in front of the robot, each hinged on a vertical post
at its +y edge and opening inwards (away from the robot) when pushed. Only one of them is
unlocked; the other two have their hinge locked and do not move at all when pushed. The expert
pushes the doors in a random order, one at a time, returns to its home pose after every locked
door, and stops once a door swings open. A short-horizon task with little memory demand (the
paper's control case): at most three attempts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maniskill_tasks.definitions.common import DOWN, GRIPPER_CLOSED, Waypoint, world_to_base

N_DOORS = 3
DOOR_WIDTH = 0.11  # along y
DOOR_HEIGHT = 0.14
DOOR_THICKNESS = 0.012
DOOR_PITCH = 0.135  # centre-to-centre distance along y
POST_RADIUS = 0.008
DOOR_GAP = 0.004  # the door's lower edge floats this far above the table (no table friction)
MAX_ANGLE = 1.4  # an unlocked door opens up to this angle (radians)
OPEN_ANGLE = 0.5  # success: the unlocked door is open at least this far (radians)
FRONT_X = 0.07  # nominal world x of the doors' front faces (clear of the hand at home)
JITTER = 0.02  # half-range of the uniform jitter of the row's position (x and y)
MAX_EPISODE_STEPS = 200

#: The gripper stays closed for the whole episode (the robot starts with it closed): the closed
#: fingers are the pusher, and the gripper state at home is the same before and after a push.
GRIPPER = GRIPPER_CLOSED
HOME_FINGER_QPOS = 0.0
PUSH_EULER = DOWN.copy()
#: Home TCP position (base frame), where the expert starts and returns after a failed attempt.
HOME_POS = np.array([0.615, 0.0, 0.17])
HOME_EULER = DOWN.copy()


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


def door_limits(ep: OpenDoorEpisode) -> np.ndarray:
    """(N_DOORS, 2) hinge limits: ``[0, MAX_ANGLE]`` for the unlocked door, ``[0, 0]`` for the others."""
    lim = np.zeros((N_DOORS, 2))
    lim[ep.unlocked, 1] = MAX_ANGLE
    return lim


def is_success(door_angles: np.ndarray, ep: OpenDoorEpisode) -> bool:
    """The unlocked door is open by at least :data:`OPEN_ANGLE`."""
    return bool(np.asarray(door_angles)[ep.unlocked] >= OPEN_ANGLE)


def expert_plan(ep: OpenDoorEpisode, order: np.ndarray) -> list[Waypoint]:
    """Waypoints (base frame) that push the doors in ``order`` until the unlocked one opens.

    A locked door is pushed until the push times out (the hand cannot get through), then the
    hand backs off and returns home; the plan ends after the push that opens the unlocked door.
    """
    plan: list[Waypoint] = []
    # the fingertips touch the top 4 cm of the door; the hand's body passes above its top edge
    z = DOOR_GAP + DOOR_HEIGHT - 0.03
    lead = 0.011  # distance from the TCP to the front face of the closed fingers
    for k in order:
        k = int(k)
        y = hinge_position(ep, k)[1] - 0.7 * DOOR_WIDTH
        pre = world_to_base([ep.front_x - lead - 0.04, y, z])
        push = world_to_base([ep.front_x - lead + 0.075, y, z])
        plan += [
            Waypoint(pre + [0, 0, 0.06], PUSH_EULER, GRIPPER, label=f"above door {k}"),
            Waypoint(pre, PUSH_EULER, GRIPPER, speed=0.015, label=f"in front of door {k}"),
            Waypoint(push, PUSH_EULER, GRIPPER, speed=0.008, tol=0.01, max_steps=22, label=f"push door {k}"),
        ]
        if k == ep.unlocked:
            break
        plan += [
            Waypoint(pre, PUSH_EULER, GRIPPER, speed=0.015, label=f"back off door {k}"),
            Waypoint(HOME_POS, HOME_EULER, GRIPPER, tol=0.015, label="home"),
        ]
    return plan
