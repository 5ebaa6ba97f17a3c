"""Probe-Insert, simulator-free: layout, randomization, hidden variable, success and expert plan.

A square peg stands on the table beside a fixture with three identical square holes. Only one
hole is deep enough to take the peg at full depth; the other two have a floor a few centimetres
below the rim that stops the peg early. The expert picks the peg up, goes to a ready pose above
the fixture, and probes the holes in a random order: it lowers the peg into a hole with a target
at full depth; where the peg is stopped short it pulls it back out and returns to the ready pose
(the scene then looks as before the probe), and it stops once the peg sinks in to full depth.
Probing a hole again after it stopped the peg is the task's failure mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from memory_manip.common import (DOWN, GRIPPER_CLOSED, GRIPPER_OPEN, index_variable, TriedCountProgress,
                                  Waypoint, world_to_base)

N_HOLES = 3
PEG_HALF = (0.01, 0.01, 0.05)  # the square peg (x, y, half length); its frame is at its centre
HOLE_HALF = 0.0155  # half side of a square hole (5.5 mm clearance around the peg)
HOLE_PITCH = 0.09  # hole centre-to-centre distance along y
FIXTURE_TOP = 0.06  # height of the fixture's top face (the holes' rims)
FIXTURE_HALF_X = 0.045
SHALLOW_FLOOR = 0.035  # a shallow hole's floor: the peg enters 2.5 cm and stops
DEEP_FLOOR = 0.0  # the deep hole goes down to the table: 6 cm
INSERTED_BOTTOM = 0.015  # success: the peg's lower end below this height inside the deep hole (>= 4.5 cm in)
ENTERED_BOTTOM = FIXTURE_TOP - 0.01  # a hole counts as probed once the peg's lower end is 1 cm inside it
LEFT_BOTTOM = FIXTURE_TOP + 0.01  # ... and as left once the lower end is 1 cm above the rim again
FIXTURE_X = 0.08  # nominal world x of the hole row
FIXTURE_Y = 0.04  # nominal world y of the middle hole
PEG_XY = (-0.02, -0.15)  # nominal world xy of the peg at reset
JITTER = 0.015
MAX_EPISODE_STEPS = 450

HOME_FINGER_QPOS = 0.04
HOME_POS = np.array([0.615, 0.0, 0.16])
HOME_EULER = DOWN.copy()
GRASP_FROM_BOTTOM = 0.085  # the TCP holds the peg this far above its lower end
CARRY_BOTTOM = 0.09  # the peg's lower end while carrying (3 cm above the fixture)
APPROACH_BOTTOM = FIXTURE_TOP + 0.008  # lower end just above a rim before a probe
INSERT_MAX_LAG = 0.006  # the guarded insertion stops advancing its target this far ahead of the hand


@dataclass(frozen=True)
class ProbeInsertEpisode:
    """One episode's layout and hidden variable.

    Attributes
    ----------
    fixture_x, fixture_y : world xy of the middle hole (visible).
    peg_x, peg_y : world xy of the peg at reset (visible).
    deep : index (0, 1, 2 from -y to +y) of the hole that takes the peg at full depth (hidden).
    """

    fixture_x: float
    fixture_y: float
    peg_x: float
    peg_y: float
    deep: int

    def to_vector(self) -> np.ndarray:
        """Flat float vector for the simulator's saved state."""
        return np.array([self.fixture_x, self.fixture_y, self.peg_x, self.peg_y, float(self.deep)])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "ProbeInsertEpisode":
        """Inverse of :meth:`to_vector`."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        return cls(float(v[0]), float(v[1]), float(v[2]), float(v[3]), int(round(v[4])))


def sample_episode(rng: np.random.Generator, options: dict | None = None) -> ProbeInsertEpisode:
    """Draw a layout and the deep hole; ``options["deep"]`` fixes the hidden variable."""
    options = options or {}
    fx, fy = np.array([FIXTURE_X, FIXTURE_Y]) + rng.uniform(-JITTER, JITTER, 2)
    px, py = np.asarray(PEG_XY) + rng.uniform(-JITTER, JITTER, 2)
    deep = int(rng.integers(N_HOLES))
    if options.get("deep") is not None:
        deep = int(options["deep"])
        if not 0 <= deep < N_HOLES:
            raise ValueError(f"options['deep'] must be in 0..{N_HOLES - 1}, got {deep}")
    return ProbeInsertEpisode(float(fx), float(fy), float(px), float(py), deep)


def hole_offsets() -> list[float]:
    """y of every hole's centre relative to the middle hole."""
    return [(k - (N_HOLES - 1) / 2) * HOLE_PITCH for k in range(N_HOLES)]


def fixture_boxes() -> list[tuple[tuple, tuple, bool]]:
    """The fixture as boxes ``(centre, half size, solid)`` in its frame (the middle hole's centre on the table).

    Solid blocks at both ends, between the holes and in front of and behind each hole, and in
    every hole the same dark floor plate 2.5 cm down (``solid=False``: visual only; the
    shallow holes' stops are separate plugs, so the holes look the same).
    """
    h, top, hx = HOLE_HALF, FIXTURE_TOP, FIXTURE_HALF_X
    ys = hole_offsets()
    y_end = ys[-1] + h + 0.03
    boxes = []
    edges = [-y_end] + [y for k in ys for y in (k - h, k + h)] + [y_end]
    for y0, y1 in zip(edges[0::2], edges[1::2]):
        boxes.append(((0.0, (y0 + y1) / 2, top / 2), (hx, (y1 - y0) / 2, top / 2), True))
    for y in ys:
        for side in (-1, 1):
            boxes.append(((side * (h + hx) / 2, y, top / 2), ((hx - h) / 2, h, top / 2), True))
        boxes.append(((0.0, y, SHALLOW_FLOOR - 0.001), (h, h, 0.001), False))
    return boxes


#: half size of the plug that stops the peg in a shallow hole (it fills the hole up to its floor)
PLUG_HALF = (HOLE_HALF - 0.0005, HOLE_HALF - 0.0005, SHALLOW_FLOOR / 2)

def hole_xy(ep: ProbeInsertEpisode, k: int) -> np.ndarray:
    """World xy of hole ``k``'s centre."""
    return np.array([ep.fixture_x, ep.fixture_y + (k - (N_HOLES - 1) / 2) * HOLE_PITCH])


def hole_floors(ep: ProbeInsertEpisode) -> np.ndarray:
    """(N_HOLES,) floor height of every hole: :data:`DEEP_FLOOR` for the deep one, :data:`SHALLOW_FLOOR` else."""
    floors = np.full(N_HOLES, SHALLOW_FLOOR)
    floors[ep.deep] = DEEP_FLOOR
    return floors


def peg_bottom(peg_pos: np.ndarray) -> float:
    """Height of the peg's lower end (the peg stays near upright, so its centre minus half its length)."""
    return float(np.asarray(peg_pos)[2] - PEG_HALF[2])


def hole_under_peg(ep: ProbeInsertEpisode, peg_pos: np.ndarray) -> int:
    """Index of the hole whose opening the peg's axis is in, or -1."""
    p = np.asarray(peg_pos, dtype=np.float64)
    for k in range(N_HOLES):
        if np.all(np.abs(p[:2] - hole_xy(ep, k)) < HOLE_HALF):
            return k
    return -1


# ----------------------------------------------------------------------------- task progress
#: hole status values kept in the task progress
UNTOUCHED, PROBED, LEFT = 0, 1, 2


def update_status(status: np.ndarray, ep: ProbeInsertEpisode, peg_pos: np.ndarray) -> tuple[np.ndarray, bool]:
    """Advance every hole's status from the peg's position; also return whether a left hole was entered again."""
    status = np.asarray(status, dtype=np.int64).copy()
    k, bottom = hole_under_peg(ep, peg_pos), peg_bottom(peg_pos)
    reprobed = False
    if k >= 0 and bottom < ENTERED_BOTTOM:
        if status[k] == UNTOUCHED:
            status[k] = PROBED
        elif status[k] == LEFT:
            reprobed = True
    for j in range(N_HOLES):
        if status[j] == PROBED and (j != k or bottom > LEFT_BOTTOM):
            status[j] = LEFT
    return status, reprobed


def is_success(ep: ProbeInsertEpisode, peg_pos: np.ndarray) -> bool:
    """The peg stands in the deep hole at (nearly) full depth."""
    return hole_under_peg(ep, peg_pos) == ep.deep and peg_bottom(peg_pos) < INSERTED_BOTTOM


def expert_plan(ep: ProbeInsertEpisode, order: np.ndarray) -> list[Waypoint]:
    """Waypoints (base frame): pick the peg, then probe the holes in ``order`` until one takes it."""
    e, o, c = DOWN, GRIPPER_OPEN, GRIPPER_CLOSED
    g = GRASP_FROM_BOTTOM
    peg_grasp = world_to_base([ep.peg_x, ep.peg_y, g])
    ready = world_to_base([ep.fixture_x - 0.05, ep.fixture_y, CARRY_BOTTOM + g + 0.02])
    plan = [
        Waypoint(peg_grasp + [0, 0, 0.06], e, o, tol=0.01, label="above peg"),
        Waypoint(peg_grasp, e, o, speed=0.01, tol=0.004, label="reach peg"),
        Waypoint(peg_grasp, e, c, tol=0.006, hold=8, label="grasp peg"),
        Waypoint(peg_grasp + [0, 0, 0.08], e, c, speed=0.012, tol=0.01, label="lift peg"),
    ]
    for k in order:
        k = int(k)
        xy = hole_xy(ep, k)
        plan += [
            Waypoint(ready, e, c, tol=0.01, label="ready"),
            Waypoint(world_to_base([*xy, CARRY_BOTTOM + g]), e, c, tol=0.006, label=f"above hole {k}"),
            Waypoint(world_to_base([*xy, APPROACH_BOTTOM + g]), e, c, speed=0.008, tol=0.003, hold=3,
                     label=f"align over hole {k}"),
            # guarded push to full depth (+2 mm): a shallow floor stops the peg 2.5 cm in, the target
            # then stops running ahead of the hand (bounded force, no slip) and the push times out
            Waypoint(world_to_base([*xy, DEEP_FLOOR + g - 0.002]), e, c, speed=0.0025, tol=0.004, max_steps=34,
                     max_lag=INSERT_MAX_LAG, label=f"insert into hole {k}"),
        ]
        if k == ep.deep:
            break
        plan += [Waypoint(world_to_base([*xy, CARRY_BOTTOM + g]), e, c, speed=0.008, tol=0.008,
                          label=f"pull out of hole {k}")]
    return plan


class ProbeInsertRules(TriedCountProgress):
    """The task's rules on top of a simulator binding, shared by the ManiSkill task and the PyBullet twin.

    A binding mixes this class in before its simulator base class and provides ``peg_pose()``
    ((7,) world pose of the peg's centre, quaternion wxyz) and ``self.episode``.
    """

    PROGRESS_NAME = "holes_probed"
    N_SEARCH = N_HOLES
    HOME_FINGER_QPOS = HOME_FINGER_QPOS
    FAILURE_NAME = "reprobed_hole"
    MAX_EPISODE_STEPS = MAX_EPISODE_STEPS
    #: third-person camera (world frame) and its vertical field of view, the same in both
    #: simulators: low in front of the fixture, where the peg's depth in a hole shows
    third_camera_eye = (0.45, 0.05, 0.25)
    third_camera_target = (0.03, 0.0, 0.06)
    third_camera_fov = np.deg2rad(45)
    episode: ProbeInsertEpisode

    def peg_pose(self) -> np.ndarray:  # pragma: no cover - provided by the simulator binding
        raise NotImplementedError

    def definition_sample(self, rng: np.random.Generator, options: dict) -> ProbeInsertEpisode:
        return sample_episode(rng, options)

    def _reset_progress(self) -> None:
        self.status = np.zeros(N_HOLES, dtype=np.int64)
        self.reprobed = False

    def _after_control_step(self) -> None:
        self.status, reprobed = update_status(self.status, self.episode, self.peg_pose()[:3])
        self.reprobed = self.reprobed or reprobed

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector(), "status": self.status.astype(np.float64),
                "reprobed": np.array([float(self.reprobed)])}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = ProbeInsertEpisode.from_vector(vecs["episode"])
        self.status = np.round(vecs["status"]).astype(np.int64)
        self.reprobed = bool(vecs["reprobed"][0] > 0.5)

    def visible_state(self) -> np.ndarray:
        """Peg pose (7) and the fixture's xy (2)."""
        ep = self.episode
        return np.concatenate([self.peg_pose(), [ep.fixture_x, ep.fixture_y]])

    def _evaluate_np(self) -> dict[str, Any]:
        return {"success": is_success(self.episode, self.peg_pose()[:3]), "fail": bool(self.reprobed)}

    def expert_plan(self, order: np.ndarray) -> list[Waypoint]:
        """The waypoint plan for this episode and search ``order``."""
        return expert_plan(self.episode, order)

    def privileged_info(self) -> dict[str, Any]:
        return {"deep": self.episode.deep, "status": self.status.tolist(), "reprobed": self.reprobed}


# ----------------------------------------------------------------------------- hiding and evidence
#: the reset option that sets the hidden variable
HIDDEN_KEY = "deep"
#: the hiding check is made at reset (``None``), not at a later stage of the expert's plan
HIDING_STAGE = None
#: the expert waypoint (label prefix) at whose end an attempt's outcome is in view: the peg is
#: pushed into a hole: it sinks in to full depth, or stops 2.5 cm in
EVIDENCE_WAYPOINT = "insert into hole"

hidden_options, target_options = index_variable(HIDDEN_KEY, N_HOLES)
