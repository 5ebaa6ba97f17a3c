"""Stack-Lego, simulator-free: layout, randomization, hidden variable, success and expert plan.

A base block with a round stud on top stands between two blocks that look the same from every
side; only one of them has a hollow bottom that fits over the stud. The other one's bottom is
solid: set on the base it rests on the stud's crown, off its centre of mass, and tips over as
soon as the grip loosens. The expert tries a block: picks it, lowers it onto the base, loosens
its grip and looks. A block that seats stays upright and flush (success); a block that tips is
a failed stack: the expert grips it again (the fingers square it up), carries it back to its
spot, lets go and returns home, so the scene again looks as it did at the start; then it tries
the other block. Trying the block that already failed again is the task's failure mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from memory_manip.common import (DOWN, GRIPPER_CLOSED, GRIPPER_OPEN, index_variable, TriedCountProgress,
                                  Waypoint, world_to_base)

N_BLOCKS = 2
BLOCK_HALF = 0.02  # the blocks are 4 cm cubes (their frame at the bottom face's centre)
BOTTOM_H = 0.015  # height of a block's bottom part (hollow or solid)
WALL = 0.005  # wall thickness of the hollow bottom (its cavity is 3 x 3 x 1.5 cm)
BASE_HALF = (0.03, 0.03, 0.015)  # the base block (its bottom on the table)
BASE_TOP = 2 * BASE_HALF[2]
STUD_RADIUS = 0.009  # the stud: a sphere centred on the base's top face, 9 mm proud
STUD_OFFSET_Y = 0.004  # the stud sits this far off the base's centre (+y): a solid block tips to -y
BLOCK_Y = (-0.13, 0.13)  # nominal world y of the two blocks' spots
ROW_X = 0.03  # nominal world x of the row (blocks and base)
JITTER = 0.015
SEATED_TOL = 0.004  # success: the block's bottom within this of the base's top ...
CENTRED_TOL = 0.012  # ... its centre within this (xy) of the base's centre ...
UPRIGHT_COS = np.cos(np.deg2rad(6.0))  # ... it stands upright ...
RELEASED_WIDTH = 0.048  # ... and the fingers have let go of it (opening at least this wide)
ON_BASE_Z = BASE_TOP + 0.025  # a block counts as tried once its bottom is this low over the base
BACK_TOL = 0.015  # a tried block counts as returned once back this close (xy) to its spot, on the table
MAX_EPISODE_STEPS = 450

HOME_FINGER_QPOS = 0.04
HOME_POS = np.array([0.615, 0.0, 0.16])
HOME_EULER = DOWN.copy()
GRASP_Z = 0.028  # TCP height above a block's bottom face when it is grasped
CARRY_Z = 0.13  # TCP height (world) while carrying
#: gripper command that loosens the grip: ManiSkill's Panda maps [-1, 1] to finger targets
#: [-0.01, 0.04] m, so 0.4 is 0.025 m per finger, 5 mm clear of each face of a 4 cm block
LOOSE = 0.4
LOOK_STEPS = 12  # the expert watches the loosened block this many steps


@dataclass(frozen=True)
class StackLegoEpisode:
    """One episode's layout and hidden variable.

    Attributes
    ----------
    row_x, base_y : world x of the row and y of the base (visible).
    good : index (0 at -y, 1 at +y) of the block with the hollow, stackable bottom (hidden).
    """

    row_x: float
    base_y: float
    good: int

    def to_vector(self) -> np.ndarray:
        """Flat float vector for the simulator's saved state."""
        return np.array([self.row_x, self.base_y, float(self.good)])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "StackLegoEpisode":
        """Inverse of :meth:`to_vector`."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        return cls(float(v[0]), float(v[1]), int(round(v[2])))


def sample_episode(rng: np.random.Generator, options: dict | None = None) -> StackLegoEpisode:
    """Draw a layout and the stackable block; ``options["good"]`` fixes the hidden variable."""
    options = options or {}
    row_x = ROW_X + rng.uniform(-JITTER, JITTER)
    base_y = rng.uniform(-JITTER, JITTER)
    good = int(rng.integers(N_BLOCKS))
    if options.get("good") is not None:
        good = int(options["good"])
        if not 0 <= good < N_BLOCKS:
            raise ValueError(f"options['good'] must be in 0..{N_BLOCKS - 1}, got {good}")
    return StackLegoEpisode(row_x, base_y, good)


#: the solid block's plug (the cavity filled) stops this far above the bottom face, so that both
#: blocks stand on the table on the very same four wall rims: with the same contacts and the same
#: mass (:data:`BLOCK_MASS`) they settle identically (v0's solid bottom touched the table with its
#: whole face and settled 7 micrometres elsewhere within 15 steps, a leak of the hidden variable)
PLUG_GAP = 0.001
#: both blocks weigh the same (a 4 cm cube of density 400 kg/m^3), centre of mass at their middle
BLOCK_MASS = 400.0 * (2 * BLOCK_HALF) ** 3


def block_collision_boxes(hollow: bool) -> list[tuple[tuple, tuple]]:
    """A block's collision boxes ``(centre, half size)`` in its frame (the bottom face's centre).

    The top part is solid; the bottom part is four walls around a 3 x 3 x 1.5 cm cavity, which
    fits over the stud in the hollow block and is filled, but for a 1 mm gap at the bottom
    (:data:`PLUG_GAP`), in the solid one. Both blocks look like the same plain cube.
    """
    h, w, hb = BLOCK_HALF, WALL, BOTTOM_H
    boxes = [((0.0, 0.0, hb + (2 * h - hb) / 2), (h, h, (2 * h - hb) / 2))]
    for cx, cy, hx, hy in ((h - w / 2, 0, w / 2, h), (-h + w / 2, 0, w / 2, h),
                           (0, h - w / 2, h - w, w / 2), (0, -h + w / 2, h - w, w / 2)):
        boxes.append(((cx, cy, hb / 2), (hx, hy, hb / 2)))
    if not hollow:
        boxes.append(((0.0, 0.0, (PLUG_GAP + hb) / 2), (h - w, h - w, (hb - PLUG_GAP) / 2)))
    return boxes


def block_inertia() -> np.ndarray:
    """(3,) principal moments of inertia of either block (a uniform 4 cm cube of :data:`BLOCK_MASS`)."""
    return np.full(3, BLOCK_MASS * (2 * BLOCK_HALF) ** 2 / 6)


def block_spot(ep: StackLegoEpisode, k: int) -> np.ndarray:
    """World xy of block ``k``'s spot on the table."""
    return np.array([ep.row_x, ep.base_y + BLOCK_Y[k]])


def base_xy(ep: StackLegoEpisode) -> np.ndarray:
    """World xy of the base's centre."""
    return np.array([ep.row_x, ep.base_y])


def up_cos(quat: np.ndarray) -> float:
    """Cosine of the angle between a body's z axis and the world's (quaternion ``(w, x, y, z)``)."""
    q = np.asarray(quat, dtype=np.float64)  # the norm too in float64, for a float32 pose
    w, x, y, z = q / np.linalg.norm(q)
    return float(1 - 2 * (x * x + y * y))


def on_base(ep: StackLegoEpisode, pos: np.ndarray) -> bool:
    """A block (frame at its bottom face) is set on the base."""
    p = np.asarray(pos)
    return bool(np.linalg.norm(p[:2] - base_xy(ep)) < BASE_HALF[0] and p[2] < ON_BASE_Z)


# ----------------------------------------------------------------------------- task progress
#: block status values kept in the task progress
UNTOUCHED, TRIED, RETURNED = 0, 1, 2


def update_status(status: np.ndarray, ep: StackLegoEpisode, poses: np.ndarray) -> tuple[np.ndarray, bool]:
    """Advance the blocks' statuses from their poses; also return whether a returned block was tried again."""
    status = np.asarray(status, dtype=np.int64).copy()
    retried = False
    for k, pose in enumerate(np.asarray(poses)):
        p = pose[:3]
        if status[k] == UNTOUCHED and on_base(ep, p):
            status[k] = TRIED
        elif status[k] == TRIED and np.linalg.norm(p[:2] - block_spot(ep, k)) < BACK_TOL and p[2] < 0.005:
            status[k] = RETURNED
        elif status[k] == RETURNED and on_base(ep, p):
            retried = True
    return status, retried


def is_success(ep: StackLegoEpisode, poses: np.ndarray, gripper_width: float) -> bool:
    """The stackable block sits flush and upright on the base, and the hand has let go of it."""
    pose = np.asarray(poses)[ep.good]
    p = pose[:3]
    seated = abs(p[2] - BASE_TOP) < SEATED_TOL and np.linalg.norm(p[:2] - base_xy(ep)) < CENTRED_TOL
    return bool(seated and up_cos(pose[3:7]) > UPRIGHT_COS and gripper_width >= RELEASED_WIDTH)


def expert_plan(ep: StackLegoEpisode, order: np.ndarray) -> list[Waypoint]:
    """Waypoints (base frame): try the blocks in ``order`` on the base until one seats."""
    plan: list[Waypoint] = []
    e, o, c = DOWN, GRIPPER_OPEN, GRIPPER_CLOSED
    b = base_xy(ep)
    for k in order:
        k = int(k)
        s = block_spot(ep, k)
        grasp = world_to_base([*s, GRASP_Z])
        seat = world_to_base([*b, BASE_TOP + GRASP_Z - 0.002])
        plan += [
            Waypoint(world_to_base([*s, CARRY_Z]), e, o, tol=0.01, label=f"above block {k}"),
            Waypoint(grasp, e, o, speed=0.012, tol=0.005, label=f"reach block {k}"),
            Waypoint(grasp, e, c, tol=0.006, hold=6, label=f"grasp block {k}"),
            Waypoint(world_to_base([*s, CARRY_Z]), e, c, speed=0.015, tol=0.012, label=f"lift block {k}"),
            Waypoint(world_to_base([*b, CARRY_Z]), e, c, tol=0.008, label=f"carry block {k}"),
            Waypoint(world_to_base([*b, BASE_TOP + GRASP_Z + 0.02]), e, c, speed=0.01, tol=0.005,
                     label=f"over the base with block {k}"),
            # guarded: a solid bottom stops on the stud's crown, a hollow one goes down flush
            Waypoint(seat, e, c, speed=0.003, tol=0.003, max_steps=16, max_lag=0.006, label=f"set block {k} down"),
            Waypoint(seat, e, LOOSE, tol=1.0, hold=LOOK_STEPS, label=f"loosen grip on block {k}"),
        ]
        if k == ep.good:
            break
        plan += [
            # the block tipped against a finger: grip it again (which squares it up), take it back
            Waypoint(seat + [0, 0, 0.004], e, c, tol=1.0, hold=8, label=f"regrip block {k}"),
            Waypoint(world_to_base([*b, CARRY_Z]), e, c, speed=0.012, tol=0.012, label=f"lift block {k} off"),
            Waypoint(world_to_base([*s, CARRY_Z]), e, c, tol=0.008, label=f"carry block {k} back"),
            Waypoint(grasp + [0, 0, 0.003], e, c, speed=0.01, tol=0.005, max_steps=30, max_lag=0.008,
                     label=f"put block {k} down"),
            Waypoint(grasp + [0, 0, 0.003], e, o, tol=1.0, hold=5, label=f"release block {k}"),
            Waypoint(world_to_base([*s, CARRY_Z]), e, o, speed=0.015, tol=0.012, label=f"clear block {k}"),
            Waypoint(HOME_POS, HOME_EULER, o, tol=0.015, label="home"),
        ]
    return plan


class StackLegoRules(TriedCountProgress):
    """The task's rules on top of a simulator binding, shared by the ManiSkill task and the PyBullet twin.

    A binding mixes this class in before its simulator base class and provides
    ``block_poses()`` ((2, 7) world poses of the blocks' bottom-face centres, quaternion wxyz),
    ``gripper_width()`` (finger opening, metres) and ``self.episode``. The hidden variable decides
    which block gets the hollow collision bottom, so a binding builds that geometry per episode.
    """

    PROGRESS_NAME = "blocks_tried"
    N_SEARCH = N_BLOCKS
    HOME_FINGER_QPOS = HOME_FINGER_QPOS
    FAILURE_NAME = "retried_bad_block"
    MAX_EPISODE_STEPS = MAX_EPISODE_STEPS
    #: third-person camera (world frame) and its vertical field of view, the same in both
    #: simulators: in front of the row, where a tipped block shows its tilt
    third_camera_eye = (0.45, 0.0, 0.3)
    third_camera_target = (0.0, 0.0, 0.04)
    third_camera_fov = np.deg2rad(45)
    episode: StackLegoEpisode

    def block_poses(self) -> np.ndarray:  # pragma: no cover - provided by the simulator binding
        raise NotImplementedError

    def definition_sample(self, rng: np.random.Generator, options: dict) -> StackLegoEpisode:
        return sample_episode(rng, options)

    def _reset_progress(self) -> None:
        self.status = np.zeros(N_BLOCKS, dtype=np.int64)
        self.retried = False

    def _after_control_step(self) -> None:
        self.status, retried = update_status(self.status, self.episode, self.block_poses())
        self.retried = self.retried or retried

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector(), "status": self.status.astype(np.float64),
                "retried": np.array([float(self.retried)])}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = StackLegoEpisode.from_vector(vecs["episode"])
        self.status = np.round(vecs["status"]).astype(np.int64)
        self.retried = bool(vecs["retried"][0] > 0.5)

    def visible_state(self) -> np.ndarray:
        """Block poses (2 x 7) and the base's xy (2)."""
        return np.concatenate([self.block_poses().reshape(-1), base_xy(self.episode)])

    def _evaluate_np(self) -> dict[str, Any]:
        return {"success": is_success(self.episode, self.block_poses(), self.gripper_width()),
                "fail": bool(self.retried)}

    def expert_plan(self, order: np.ndarray) -> list[Waypoint]:
        """The waypoint plan for this episode and search ``order``."""
        return expert_plan(self.episode, order)

    def privileged_info(self) -> dict[str, Any]:
        return {"good": self.episode.good, "status": self.status.tolist(), "retried": self.retried}


# ----------------------------------------------------------------------------- hiding and evidence
#: the reset option that sets the hidden variable
HIDDEN_KEY = "good"
#: the hiding check is made at reset (``None``), not at a later stage of the expert's plan
HIDING_STAGE = None
#: the expert waypoint (label prefix) at whose end an attempt's outcome is in view: a block set
#: on the base is let go: it stays seated, or tips over
EVIDENCE_WAYPOINT = "loosen grip on block"

hidden_options, target_options = index_variable(HIDDEN_KEY, N_BLOCKS)
