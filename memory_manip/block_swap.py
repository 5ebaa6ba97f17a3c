"""Block-Swap, simulator-free: layout, randomization, hidden variable, success and expert plan.

A red and a blue cube stand on the table at two places, A and B, that nothing marks; a yellow
marker between them is the buffer. The robot must swap the cubes through the buffer: the cube
on A goes to the buffer, the cube on B goes to A, then the cube in the buffer goes to B. Which
colour starts on A is random per episode, so the final picture of one episode is the first
picture of another; and A and B are drawn anywhere in two 8 x 7 cm regions, several times the
placing tolerance, so once the first cube has left A nothing in view says where A was: only
memory of the first picture does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from memory_manip.common import DOWN, GRIPPER_CLOSED, GRIPPER_OPEN, Waypoint, world_to_base

CUBE_HALF = 0.02
MARKER_HALF = 0.035  # half side of the square buffer marker
ROW_X = 0.02  # nominal world x of the row (the regions' and the buffer's centre)
SLOT_Y = (-0.14, 0.14)  # world y of the centres of the regions where A and B are drawn
PLACE_HALF = (0.04, 0.035)  # half extents (x, y) of those regions: A and B are uniform in them
BUFFER_Y = 0.0
BUFFER_JITTER = 0.015  # half-range of the buffer marker's uniform xy jitter
PLACE_TOL = 0.025  # success: a cube's centre within this xy distance of its target place
RELEASED_WIDTH = 0.05  # success also needs the gripper opened at least this wide (the cube let go)
MAX_EPISODE_STEPS = 300
HOME_FINGER_QPOS = 0.04
HOME_POS = np.array([0.615, 0.0, 0.17])
HOME_EULER = DOWN.copy()
CARRY_Z = 0.12  # TCP height while carrying a cube (world)
GRASP_Z = CUBE_HALF  # TCP height when grasping a cube on the table


@dataclass(frozen=True)
class BlockSwapEpisode:
    """One episode's layout and hidden variable.

    Attributes
    ----------
    slots : (3, 2) world xy of place A, place B and the buffer. A and B are unmarked: they are seen
        only while a cube stands on them (at the start), so mid-task they are hidden; the buffer
        has a marker.
    red_on_a : 1 if the red cube starts on A (blue on B), 0 for the opposite (seen at the start).
    """

    slots: tuple
    red_on_a: int

    def slot_xy(self, i: int) -> np.ndarray:
        """World xy of slot ``i`` (0 = A, 1 = B, 2 = buffer)."""
        return np.asarray(self.slots[i], dtype=np.float64)

    def start_slot(self, cube: str) -> int:
        """The slot (0 = A, 1 = B) where ``cube`` ("red" or "blue") starts."""
        on_a = "red" if self.red_on_a else "blue"
        return 0 if cube == on_a else 1

    def to_vector(self) -> np.ndarray:
        """Flat float vector for the simulator's saved state."""
        return np.concatenate([np.asarray(self.slots, dtype=np.float64).reshape(-1), [float(self.red_on_a)]])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "BlockSwapEpisode":
        """Inverse of :meth:`to_vector`."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        return cls(tuple(map(tuple, v[:6].reshape(3, 2))), int(round(v[6])))


def sample_episode(rng: np.random.Generator, options: dict | None = None) -> BlockSwapEpisode:
    """Draw the slot positions and the initial assignment.

    ``options["red_on_a"]`` fixes the hidden variable; ``options["slots"]`` ((3, 2) world xy) fixes
    the layout (the aliasing test uses both to build two episodes on the same table).
    """
    options = options or {}
    nominal = np.array([[ROW_X, SLOT_Y[0]], [ROW_X, SLOT_Y[1]], [ROW_X, BUFFER_Y]])
    half = np.array([PLACE_HALF, PLACE_HALF, (BUFFER_JITTER, BUFFER_JITTER)])
    slots = nominal + rng.uniform(-half, half)
    red_on_a = int(rng.integers(2))
    if options.get("slots") is not None:
        slots = np.asarray(options["slots"], dtype=np.float64).reshape(3, 2)
    if options.get("red_on_a") is not None:
        red_on_a = int(bool(options["red_on_a"]))
    return BlockSwapEpisode(tuple(map(tuple, slots)), red_on_a)


def target_slot(ep: BlockSwapEpisode, cube: str) -> int:
    """The slot ``cube`` must end on: the other cube's starting slot."""
    return 1 - ep.start_slot(cube)


def rests_on(pos: np.ndarray, xy: np.ndarray) -> bool:
    """A cube at ``pos`` rests on the place at world ``xy``: its centre within :data:`PLACE_TOL`
    (xy) and on the table, not held above it."""
    pos = np.asarray(pos)
    return bool(np.linalg.norm(pos[:2] - xy) < PLACE_TOL and pos[2] < CUBE_HALF + 0.01)


def is_success(red_pos: np.ndarray, blue_pos: np.ndarray, gripper_width: float, ep: BlockSwapEpisode) -> bool:
    """Both cubes rest on the other's starting slot (xy within :data:`PLACE_TOL`) and are let go."""
    swapped = all(rests_on(p, ep.slot_xy(target_slot(ep, cube))) for cube, p in (("red", red_pos), ("blue", blue_pos)))
    return bool(swapped and gripper_width >= RELEASED_WIDTH)


def measure_progress(red_pos: np.ndarray, blue_pos: np.ndarray, ep: BlockSwapEpisode) -> dict[str, float]:
    """How far the swap has got: ``parked`` (1 while the cube that started on A rests in the
    buffer, the first step of the plan) and ``blocks_placed`` (how many cubes rest on their
    target place, 0-2); with their maxima over an episode a time-out reads as "never parked",
    "parked but placed none" or "placed one"."""
    poses = {"red": red_pos, "blue": blue_pos}
    first = "red" if ep.red_on_a else "blue"
    placed = sum(rests_on(p, ep.slot_xy(target_slot(ep, cube))) for cube, p in poses.items())
    return {"parked": float(rests_on(poses[first], ep.slot_xy(2))), "blocks_placed": float(placed)}


def is_failure(red_pos: np.ndarray, blue_pos: np.ndarray) -> bool:
    """A cube fell off the table."""
    return bool(min(np.asarray(red_pos)[2], np.asarray(blue_pos)[2]) < -0.02)


def _pick_place(src: np.ndarray, dst: np.ndarray, what: str) -> list[Waypoint]:
    e, o, c = DOWN, GRIPPER_OPEN, GRIPPER_CLOSED
    s_hi, s_lo = world_to_base([*src, CARRY_Z]), world_to_base([*src, GRASP_Z])
    d_hi, d_lo = world_to_base([*dst, CARRY_Z]), world_to_base([*dst, GRASP_Z + 0.003])
    return [
        Waypoint(s_hi, e, o, tol=0.012, label=f"above {what}"),
        Waypoint(s_lo, e, o, speed=0.012, tol=0.006, label=f"reach {what}"),
        Waypoint(s_lo, e, c, speed=0.012, tol=0.006, hold=6, label=f"grasp {what}"),
        Waypoint(s_hi, e, c, speed=0.015, tol=0.012, label=f"lift {what}"),
        Waypoint(d_hi, e, c, tol=0.01, label=f"carry {what}"),
        Waypoint(d_lo, e, c, speed=0.012, tol=0.006, label=f"lower {what}"),
        Waypoint(d_lo, e, o, tol=0.006, hold=4, label=f"release {what}"),
        Waypoint(d_hi, e, o, speed=0.015, tol=0.012, label=f"clear {what}"),
    ]


def expert_plan(ep: BlockSwapEpisode, order: np.ndarray | None = None) -> list[Waypoint]:
    """Waypoints (base frame): A -> buffer, B -> A, buffer -> B, then home. ``order`` is unused."""
    a, b, buf = ep.slot_xy(0), ep.slot_xy(1), ep.slot_xy(2)
    plan = _pick_place(a, buf, "cube on A") + _pick_place(b, a, "cube on B") + _pick_place(buf, b, "cube in buffer")
    plan.append(Waypoint(HOME_POS, HOME_EULER, GRIPPER_OPEN, tol=0.015, label="home"))
    return plan


class BlockSwapRules:
    """The task's rules on top of a simulator binding, shared by the ManiSkill task and the PyBullet twin.

    A binding mixes this class in before its simulator base class and provides ``cube_poses()``
    (the red and the blue cube's world poses, position and quaternion wxyz, 7 each) and
    ``self.episode``; its simulator base class provides ``gripper_width()`` (metres).
    """

    FAILURE_NAME = "cube_off_table"
    HOME_FINGER_QPOS = HOME_FINGER_QPOS
    MAX_EPISODE_STEPS = MAX_EPISODE_STEPS
    #: third-person camera (world frame) and its vertical field of view, the same in both
    #: simulators: in front of the row
    third_camera_eye = (0.45, 0.0, 0.4)
    third_camera_target = (0.0, 0.0, 0.02)
    third_camera_fov = np.deg2rad(50)
    episode: BlockSwapEpisode

    def cube_poses(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - provided by the binding
        raise NotImplementedError

    def definition_sample(self, rng: np.random.Generator, options: dict) -> BlockSwapEpisode:
        return sample_episode(rng, options)

    def visible_state(self) -> np.ndarray:
        """Both cubes' poses (2 x 7) and the buffer marker's xy (2); places A and B are not in it."""
        red, blue = self.cube_poses()
        return np.concatenate([red, blue, self.episode.slot_xy(2)])

    def _evaluate_np(self) -> dict[str, Any]:
        red, blue = self.cube_poses()
        return {"success": is_success(red[:3], blue[:3], self.gripper_width(), self.episode),
                "fail": is_failure(red[:3], blue[:3])}

    def expert_plan(self, order: np.ndarray) -> list[Waypoint]:
        """The waypoint plan for this episode (``order`` is unused: nothing to search)."""
        return expert_plan(self.episode, order)

    def progress(self) -> dict[str, float]:
        """:func:`measure_progress` of the cubes' current poses; never a policy input."""
        red, blue = self.cube_poses()
        return measure_progress(red[:3], blue[:3], self.episode)

    def privileged_info(self) -> dict[str, Any]:
        return {"red_on_a": self.episode.red_on_a, "slots": np.asarray(self.episode.slots).tolist()}

    @staticmethod
    def derived_memory_targets(task: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """What the placing moves turn on, from rows of the task state (``episode``):
        ``places_ab`` (S, 4), the world xy of A then B. Once a cube has left its place nothing in
        view says where that was, and the cubes must go back there within :data:`PLACE_TOL`."""
        return {"places_ab": np.asarray(task["episode"], dtype=np.float64)[:, :4]}


# ----------------------------------------------------------------------------- hiding and evidence
#: the reset option that sets the hidden variable at the hiding stage: where A was
HIDDEN_KEY = "slots"
#: the hiding check is made here, not at reset (at reset the cubes stand on A and B, in view):
#: the first cube has been put in the buffer and the hand is rising from it, A is empty
HIDING_STAGE = "above cube on B"
#: no attempt has an outcome to show: A and B are in view at the start, while the cubes stand on them
EVIDENCE_WAYPOINT = None
def hidden_options(ep: BlockSwapEpisode) -> list[dict]:
    """Reset options that keep ``ep``'s assignment, B and buffer, with A at ``ep``'s place or elsewhere in its region.

    The other places are three corners of A's region (at 80% of its half extents), the three
    farthest from ``ep``'s A: each at least 4 cm from it, more than :data:`PLACE_TOL`, so a cube
    put where A was in one episode misses it in another.
    """
    centre, half = np.array([ROW_X, SLOT_Y[0]]), 0.8 * np.asarray(PLACE_HALF)
    corners = [centre + half * np.array(s) for s in ((-1, -1), (-1, 1), (1, -1), (1, 1))]
    a = ep.slot_xy(0)
    corners.sort(key=lambda c: -np.linalg.norm(c - a))
    out = []
    for place in [a] + corners[:3]:
        slots = np.array(ep.slots, dtype=np.float64)
        slots[0] = place
        out.append({"red_on_a": ep.red_on_a, HIDDEN_KEY: slots.tolist()})
    return out
