"""Uncover-Blocks, simulator-free: layout, randomization, hidden variable, success and expert plan.

Three identical upturned cups ("covers", open at the bottom, a knob on top) stand in a row in
front of the robot; a small red block hides under one of them. The expert lifts the covers one
at a time in a random order by their knobs; when nothing is underneath it puts the cover back
where it stood, lets go and returns home, so the scene looks as it did at the start; it stops
as soon as a lifted cover shows the block. Success is the block's cover lifted (the block
visible); lifting a cover again after it was found empty and put back is the task's failure.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from memory_manip.common import (DOWN, GRIPPER_CLOSED, GRIPPER_OPEN, index_variable, TriedCountProgress,
                                  Waypoint, world_to_base)

N_COVERS = 3
PITCH = 0.13  # cover centre-to-centre distance along y
COVER_HALF = (0.035, 0.035, 0.03)  # outer half sizes of a cover's body (x, y, z); the rim is at z = 0
COVER_WALL = 0.004  # wall thickness (the top plate is as thick)
KNOB_HALF = (0.014, 0.014, 0.015)  # the knob on top, what the gripper grasps
KNOB_Z = 2 * COVER_HALF[2] + KNOB_HALF[2]  # knob centre above the rim
BLOCK_HALF = 0.02  # the hidden red cube (4 cm: ~12 px wide in the 128 px third view)
ROW_X = 0.03  # nominal world x of the row
JITTER = 0.02  # half-range of the row's uniform xy jitter
LIFTED_Z = 0.05  # a cover counts as lifted (and the block under it as uncovered) once its rim is this high
PUT_BACK_Z = 0.006  # a lifted cover counts as put back once its rim is this low again
MAX_EPISODE_STEPS = 400

HOME_FINGER_QPOS = 0.04
HOME_POS = np.array([0.615, 0.0, 0.16])
HOME_EULER = DOWN.copy()
LIFT_TCP_DZ = 0.09  # how far the expert lifts a cover (rim 9 cm above the table: the block is seen)
APPROACH_DZ = 0.06  # the hand comes down onto a knob from this far above it


@dataclass(frozen=True)
class UncoverBlocksEpisode:
    """One episode's layout and hidden variable.

    Attributes
    ----------
    row_x, center_y : world position of the row of covers (visible).
    block : index (0, 1, 2 from -y to +y) of the cover that hides the block (hidden).
    """

    row_x: float
    center_y: float
    block: int

    def to_vector(self) -> np.ndarray:
        """Flat float vector for the simulator's saved state."""
        return np.array([self.row_x, self.center_y, float(self.block)])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "UncoverBlocksEpisode":
        """Inverse of :meth:`to_vector`."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        return cls(float(v[0]), float(v[1]), int(round(v[2])))


def sample_episode(rng: np.random.Generator, options: dict | None = None) -> UncoverBlocksEpisode:
    """Draw a layout and the block's cover; ``options["block"]`` fixes the hidden variable."""
    options = options or {}
    row_x = ROW_X + rng.uniform(-JITTER, JITTER)
    center_y = rng.uniform(-JITTER, JITTER)
    block = int(rng.integers(N_COVERS))
    if options.get("block") is not None:
        block = int(options["block"])
        if not 0 <= block < N_COVERS:
            raise ValueError(f"options['block'] must be in 0..{N_COVERS - 1}, got {block}")
    return UncoverBlocksEpisode(row_x, center_y, block)


def cover_parts() -> list[tuple[tuple, tuple, bool]]:
    """A cover as boxes ``(centre, half size, is_knob)`` in its frame (the rim's centre): top plate, four walls, knob."""
    hx, hy, hz = COVER_HALF
    w = COVER_WALL
    return [
        ((0.0, 0.0, 2 * hz - w / 2), (hx, hy, w / 2), False),
        ((hx - w / 2, 0.0, hz - w / 2), (w / 2, hy, hz - w / 2), False),
        ((-hx + w / 2, 0.0, hz - w / 2), (w / 2, hy, hz - w / 2), False),
        ((0.0, hy - w / 2, hz - w / 2), (hx - w, w / 2, hz - w / 2), False),
        ((0.0, -hy + w / 2, hz - w / 2), (hx - w, w / 2, hz - w / 2), False),
        ((0.0, 0.0, KNOB_Z), KNOB_HALF, True),
    ]

def cover_xy(ep: UncoverBlocksEpisode, k: int) -> np.ndarray:
    """World xy of cover ``k``'s centre at reset."""
    return np.array([ep.row_x, ep.center_y + (k - (N_COVERS - 1) / 2) * PITCH])


def block_position(ep: UncoverBlocksEpisode) -> np.ndarray:
    """World position of the block's centre at reset (under its cover)."""
    return np.array([*cover_xy(ep, ep.block), BLOCK_HALF])


# ----------------------------------------------------------------------------- task progress
#: cover status values kept in the task progress
UNTOUCHED, LIFTED, PUT_BACK = 0, 1, 2


def update_status(status: np.ndarray, rim_z: np.ndarray) -> tuple[np.ndarray, bool]:
    """Advance every cover's status from its rim height; also return whether a put-back cover was lifted again."""
    status = np.asarray(status, dtype=np.int64).copy()
    relifted = False
    for k, z in enumerate(np.asarray(rim_z)):
        if status[k] == UNTOUCHED and z >= LIFTED_Z:
            status[k] = LIFTED
        elif status[k] == LIFTED and z <= PUT_BACK_Z:
            status[k] = PUT_BACK
        elif status[k] == PUT_BACK and z >= LIFTED_Z:
            relifted = True
    return status, relifted


def block_visible(block_pos: np.ndarray, cover_pos: np.ndarray) -> bool:
    """The block can be seen unless a cover stands over it (footprint around it, rim below its top)."""
    b = np.asarray(block_pos, dtype=np.float64)
    for c in np.asarray(cover_pos, dtype=np.float64).reshape(-1, 3):
        over = np.all(np.abs(c[:2] - b[:2]) < np.array(COVER_HALF[:2]))
        if over and c[2] < b[2] + BLOCK_HALF + 0.01:
            return False
    return True


def is_success(block_pos: np.ndarray, cover_pos: np.ndarray) -> bool:
    """The block is uncovered: no cover stands over it any more."""
    return block_visible(block_pos, cover_pos)


def expert_plan(ep: UncoverBlocksEpisode, order: np.ndarray) -> list[Waypoint]:
    """Waypoints (base frame) that lift the covers in ``order`` until the block shows up.

    An empty cover is lowered back onto its spot and released before the hand returns home.
    """
    plan: list[Waypoint] = []
    e, o, c = DOWN, GRIPPER_OPEN, GRIPPER_CLOSED
    for k in order:
        k = int(k)
        knob = world_to_base([*cover_xy(ep, k), KNOB_Z])
        up = knob + [0, 0, LIFT_TCP_DZ]
        plan += [
            Waypoint(knob + [0, 0, APPROACH_DZ], e, o, tol=0.01, label=f"above cover {k}"),
            Waypoint(knob, e, o, speed=0.01, tol=0.005, label=f"reach cover {k}"),
            Waypoint(knob, e, c, tol=0.006, hold=6, label=f"grasp cover {k}"),
            Waypoint(up, e, c, speed=0.01, tol=0.01, label=f"lift cover {k}"),
        ]
        if k == ep.block:
            break
        plan += [
            Waypoint(up, e, c, hold=3, label=f"look under cover {k}"),
            Waypoint(knob + [0, 0, 0.002], e, c, speed=0.008, tol=0.005, max_steps=30, label=f"put back cover {k}"),
            Waypoint(knob + [0, 0, 0.002], e, o, hold=4, label=f"release cover {k}"),
            Waypoint(knob + [0, 0, APPROACH_DZ], e, o, speed=0.012, tol=0.01, label=f"clear cover {k}"),
            Waypoint(HOME_POS, HOME_EULER, o, tol=0.015, label="home"),
        ]
    return plan


class UncoverBlocksRules(TriedCountProgress):
    """The task's rules on top of a simulator binding, shared by the ManiSkill task and the PyBullet twin.

    A binding mixes this class in before its simulator base class and provides
    ``cover_poses()`` ((3, 7) world poses of the covers' rim centres, quaternion wxyz),
    ``block_position()`` ((3,) world position of the block's centre) and ``self.episode``.
    """

    PROGRESS_NAME = "covers_lifted"
    N_SEARCH = N_COVERS
    HOME_FINGER_QPOS = HOME_FINGER_QPOS
    FAILURE_NAME = "relifted_empty_cover"
    MAX_EPISODE_STEPS = MAX_EPISODE_STEPS
    #: third-person camera (world frame) and its vertical field of view, the same in both
    #: simulators: low in front of the row, looking under a lifted cover
    third_camera_eye = (0.5, 0.0, 0.3)
    third_camera_target = (0.0, 0.0, 0.04)
    third_camera_fov = np.deg2rad(45)
    episode: UncoverBlocksEpisode

    def cover_poses(self) -> np.ndarray:  # pragma: no cover - provided by the simulator binding
        raise NotImplementedError

    def block_position(self) -> np.ndarray:  # pragma: no cover - provided by the simulator binding
        raise NotImplementedError

    def definition_sample(self, rng: np.random.Generator, options: dict) -> UncoverBlocksEpisode:
        return sample_episode(rng, options)

    def _reset_progress(self) -> None:
        self.status = np.zeros(N_COVERS, dtype=np.int64)
        self.relifted = False

    def _after_control_step(self) -> None:
        self.status, relifted = update_status(self.status, self.cover_poses()[:, 2])
        self.relifted = self.relifted or relifted

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector(), "status": self.status.astype(np.float64),
                "relifted": np.array([float(self.relifted)])}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = UncoverBlocksEpisode.from_vector(vecs["episode"])
        self.status = np.round(vecs["status"]).astype(np.int64)
        self.relifted = bool(vecs["relifted"][0] > 0.5)

    def visible_state(self) -> np.ndarray:
        """Cover poses (3 x 7), the block's position (3, zeros while covered), its visibility (1)."""
        covers, b = self.cover_poses(), self.block_position()
        visible = block_visible(b, covers[:, :3])
        return np.concatenate([covers.reshape(-1), b if visible else np.zeros(3), [float(visible)]])

    def _evaluate_np(self) -> dict[str, Any]:
        return {"success": is_success(self.block_position(), self.cover_poses()[:, :3]), "fail": bool(self.relifted)}

    def expert_plan(self, order: np.ndarray) -> list[Waypoint]:
        """The waypoint plan for this episode and search ``order``."""
        return expert_plan(self.episode, order)

    def privileged_info(self) -> dict[str, Any]:
        return {"block": self.episode.block, "status": self.status.tolist(), "relifted": self.relifted}


# ----------------------------------------------------------------------------- hiding and evidence
#: the reset option that sets the hidden variable
HIDDEN_KEY = "block"
#: the hiding check is made at reset (``None``), not at a later stage of the expert's plan
HIDING_STAGE = None
#: the expert waypoint (label prefix) at whose end an attempt's outcome is in view: a cover is
#: lifted: the block under it, or nothing
EVIDENCE_WAYPOINT = "lift cover"

hidden_options, target_options = index_variable(HIDDEN_KEY, N_COVERS)
