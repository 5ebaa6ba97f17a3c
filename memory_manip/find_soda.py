"""Find-Soda, simulator-free: layout, randomization, hidden variable, success and expert plan.

A cabinet with three identical closed drawers stands in front of the robot; a soda can lies in
one of them. The expert opens the drawers one at a time in a random order by hooking its closed
fingers behind a drawer's handle bar and pulling; when the drawer is empty it pushes it shut
again, lifts the hand and returns home; it stops as soon as an opened drawer shows the soda.
Success is the soda's drawer being open (the soda visible); the soda need not be taken out.
Re-opening a drawer that was already found empty is the task's failure mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from memory_manip.common import (DOWN, GRIPPER_CLOSED, index_variable, TriedCountProgress,
                                  Waypoint, world_to_base)

N_DRAWERS = 3
PITCH = 0.14  # drawer centre-to-centre distance along y
DRAWER_WIDTH = 0.12  # outer width of a drawer (y)
DRAWER_DEPTH = 0.14  # x
WALL = 0.006  # drawer wall thickness
FLOOR_Z = (0.012, 0.018)  # z range of a drawer's floor
CABINET_TOP_Z = (0.112, 0.122)  # the cabinet's top plate: drawer contents are invisible when closed
FRONT_TOP = CABINET_TOP_Z[1]  # the front panel covers the slit under the top plate
FRONT_THICKNESS = 0.012
#: A front panel is nearly a pitch wide, so it covers the front edge of the dividers on both sides:
#: the 2 mm seam between neighbouring panels has a divider behind it. (v0's panels were a drawer
#: wide, 2 cm narrower than the pitch; through the slits beside the dividers the cameras saw the
#: soda inside a closed drawer, 1-5 pixels in 13 of 20 seeds.)
FRONT_HALF_WIDTH = PITCH / 2 - 0.001
#: Height of a drawer's side and back walls: a tray, low enough that the soda (7 cm tall) stands
#: well above them once its drawer is out and is seen from the side as well as from above.
DRAWER_WALL_TOP = 0.055
DIVIDER_THICKNESS = 0.01
DIVIDER_FRONT_X = 0.001  # the dividers start 1 mm behind the closed front panels' back faces
HANDLE_Z = 0.095  # centre height of the handle bar
HANDLE_STANDOFF = 0.058  # handle bar centre in front of the front panel's back face
HANDLE_HALF = (0.006, 0.05, 0.006)  # half sizes of the bar (x, y, z)
HANDLE_POST_Y = 0.045  # the bar's two posts sit at +-this y from the drawer centre
TRAVEL = 0.10  # a drawer opens up to this far (metres, towards the robot)
OPEN_OPENING = 0.07  # success / "opened": a drawer pulled out at least this far
CLOSED_OPENING = 0.015  # "closed again": a drawer pushed back to within this
VISIBLE_OPENING = 0.05  # the soda can be seen once its drawer is out this far
SODA_RADIUS = 0.022
SODA_HALF_HEIGHT = 0.035
SODA_X_IN_DRAWER = 0.045  # soda's x behind the front panel's back face when placed
SODA_CLEARANCE = 0.001  # the can is placed this far above its drawer's floor and drops onto it
FRONT_X = 0.08  # nominal world x of the cabinet front (the drawers' back face of the front panel)
JITTER = 0.02
MAX_EPISODE_STEPS = 350

HOME_FINGER_QPOS = 0.0  # the gripper stays closed: the closed fingers are the hook
HOME_POS = np.array([0.615, 0.0, 0.17])
HOME_EULER = DOWN.copy()
HOOK_TCP_Z = 0.092  # fingertips just below the bar; the hand stays above the cabinet top
FINGER_HALF = 0.011  # half thickness of the closed fingers along x (yaw 0)


@dataclass(frozen=True)
class FindSodaEpisode:
    """One episode's layout and hidden variable.

    Attributes
    ----------
    front_x, center_y : world position of the cabinet front (visible).
    soda : index (0, 1, 2 from -y to +y) of the drawer that holds the soda can (hidden).
    """

    front_x: float
    center_y: float
    soda: int

    def to_vector(self) -> np.ndarray:
        """Flat float vector for the simulator's saved state."""
        return np.array([self.front_x, self.center_y, float(self.soda)])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "FindSodaEpisode":
        """Inverse of :meth:`to_vector`."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        return cls(float(v[0]), float(v[1]), int(round(v[2])))


def sample_episode(rng: np.random.Generator, options: dict | None = None) -> FindSodaEpisode:
    """Draw a layout and the soda's drawer; ``options["soda"]`` fixes the hidden variable."""
    options = options or {}
    front_x = FRONT_X + rng.uniform(-JITTER, JITTER)
    center_y = rng.uniform(-JITTER, JITTER)
    soda = int(rng.integers(N_DRAWERS))
    if options.get("soda") is not None:
        soda = int(options["soda"])
        if not 0 <= soda < N_DRAWERS:
            raise ValueError(f"options['soda'] must be in 0..{N_DRAWERS - 1}, got {soda}")
    return FindSodaEpisode(front_x, center_y, soda)


def drawer_y(ep: FindSodaEpisode, k: int) -> float:
    """World y of drawer ``k``'s centre."""
    return ep.center_y + (k - (N_DRAWERS - 1) / 2) * PITCH


def soda_position(ep: FindSodaEpisode) -> np.ndarray:
    """World position of the soda can's centre at reset (its drawer closed)."""
    return np.array([ep.front_x + SODA_X_IN_DRAWER, drawer_y(ep, ep.soda), FLOOR_Z[1] + SODA_HALF_HEIGHT + SODA_CLEARANCE])


#: the drawers' slides: joint friction (N) and damping (N s/m), as SAPIEN takes them
DRAWER_FRICTION = 0.1
DRAWER_DAMPING = 5.0


def drawer_offset(k: int) -> float:
    """y of drawer ``k``'s centre line relative to the cabinet's (the cabinet frame's y)."""
    return (k - (N_DRAWERS - 1) / 2) * PITCH


def cabinet_boxes() -> list[tuple[tuple, tuple]]:
    """The cabinet's fixed boxes ``(centre, half size)`` in its frame.

    The frame's origin is on the table at the back face of the closed front panels, in the
    middle of the row; +x points away from the robot. Bottom plate, top plate, back wall and
    the dividers (which start :data:`DIVIDER_FRONT_X` behind the front panels).
    """
    half_w = N_DRAWERS * PITCH / 2
    depth = DRAWER_DEPTH + 0.01
    zt = CABINET_TOP_Z
    boxes = [((depth / 2, 0, 0.005), (depth / 2, half_w + 0.005, 0.005)),  # bottom plate
             ((depth / 2, 0, sum(zt) / 2), (depth / 2, half_w + 0.005, (zt[1] - zt[0]) / 2)),  # top
             ((depth + 0.005, 0, zt[1] / 2), (0.005, half_w + 0.005, zt[1] / 2))]  # back wall
    x0, dt = DIVIDER_FRONT_X, DIVIDER_THICKNESS
    for i in range(N_DRAWERS + 1):
        boxes.append((((depth + x0) / 2, -half_w + i * PITCH, zt[0] / 2), ((depth - x0) / 2, dt / 2, zt[0] / 2)))
    return boxes


def drawer_boxes() -> list[tuple[tuple, tuple, str]]:
    """One drawer's boxes ``(centre, half size, part)`` in its frame, ``part`` ``"tray"`` or ``"handle"``.

    The drawer's frame is the cabinet's moved to the drawer's centre line (:func:`drawer_offset`);
    the drawer slides along -x (towards the robot) by its opening. Floor, side and back walls and
    the front panel (the tray), then the handle bar and its two posts.
    """
    hw, w, f0, f1 = DRAWER_WIDTH / 2, WALL, FLOOR_Z[0], FLOOR_Z[1]
    top, ft = DRAWER_WALL_TOP, FRONT_THICKNESS
    boxes = [((DRAWER_DEPTH / 2, 0, (f0 + f1) / 2), (DRAWER_DEPTH / 2, hw, (f1 - f0) / 2), "tray")]  # floor
    for side in (-1, 1):
        boxes.append(((DRAWER_DEPTH / 2, side * (hw - w / 2), (f1 + top) / 2), (DRAWER_DEPTH / 2, w / 2, (top - f1) / 2),
                      "tray"))
    boxes.append(((DRAWER_DEPTH - w / 2, 0, (f1 + top) / 2), (w / 2, hw, (top - f1) / 2), "tray"))  # back
    boxes.append(((-ft / 2, 0, (f0 + FRONT_TOP) / 2), (ft / 2, FRONT_HALF_WIDTH, (FRONT_TOP - f0) / 2), "tray"))  # front
    hx, hy, hz = HANDLE_HALF
    boxes.append(((-HANDLE_STANDOFF, 0, HANDLE_Z), (hx, hy, hz), "handle"))  # the bar
    post_len = HANDLE_STANDOFF - ft - hx
    for side in (-1, 1):
        boxes.append(((-ft - post_len / 2, side * HANDLE_POST_Y, HANDLE_Z), (post_len / 2, 0.005, hz), "handle"))
    return boxes


# ----------------------------------------------------------------------------- task progress
#: drawer status values kept in the task progress
UNTOUCHED, OPENED, CLOSED_AGAIN = 0, 1, 2


def update_status(status: np.ndarray, openings: np.ndarray) -> tuple[np.ndarray, bool]:
    """Advance every drawer's status from its opening; also return whether an emptied drawer was re-opened."""
    status = np.asarray(status, dtype=np.int64).copy()
    reopened = False
    for k, o in enumerate(np.asarray(openings)):
        if status[k] == UNTOUCHED and o >= OPEN_OPENING:
            status[k] = OPENED
        elif status[k] == OPENED and o <= CLOSED_OPENING:
            status[k] = CLOSED_AGAIN
        elif status[k] == CLOSED_AGAIN and o >= OPEN_OPENING:
            reopened = True
    return status, reopened


def soda_visible(soda_pos: np.ndarray, ep: FindSodaEpisode) -> bool:
    """A camera can see the soda once its centre is out of the cabinet (in front of its front plane)."""
    return bool(np.asarray(soda_pos)[0] < ep.front_x)


def is_success(openings: np.ndarray, ep: FindSodaEpisode) -> bool:
    """The soda's drawer is open by at least :data:`OPEN_OPENING`."""
    return bool(np.asarray(openings)[ep.soda] >= OPEN_OPENING)


def expert_plan(ep: FindSodaEpisode, order: np.ndarray) -> list[Waypoint]:
    """Waypoints (base frame) that open the drawers in ``order`` until the soda shows up.

    Each empty drawer is pushed shut again before the hand lifts out of the handle and returns
    home, so the scene after a miss looks like the scene at the start.
    """
    plan: list[Waypoint] = []
    e, g = DOWN, GRIPPER_CLOSED
    # middle of the gap between the bar's inner face and the front panel
    hook_x = ep.front_x - (FRONT_THICKNESS + HANDLE_STANDOFF - HANDLE_HALF[0]) / 2
    # fingers' back face against the bar's inner face once the drawer is fully out (+5 mm push)
    pulled_x = ep.front_x - HANDLE_STANDOFF + HANDLE_HALF[0] + FINGER_HALF - TRAVEL - 0.005
    # fingers' front face against the front panel once the drawer is shut (+3 mm push)
    shut_x = ep.front_x - FRONT_THICKNESS - FINGER_HALF + 0.003
    for k in order:
        k = int(k)
        y = drawer_y(ep, k)
        hook = world_to_base([hook_x, y, HOOK_TCP_Z])
        plan += [
            Waypoint(hook + [0, 0, 0.06], e, g, tol=0.012, label=f"above drawer {k}"),
            Waypoint(hook, e, g, speed=0.01, tol=0.008, label=f"hook drawer {k}"),
            Waypoint(world_to_base([pulled_x, y, HOOK_TCP_Z]), e, g, speed=0.008, tol=0.008, max_steps=30,
                     label=f"pull drawer {k}"),
        ]
        if k == ep.soda:
            break
        plan += [
            Waypoint(world_to_base([shut_x, y, HOOK_TCP_Z]), e, g, speed=0.008, tol=0.006, max_steps=30,
                     label=f"push drawer {k} shut"),
            Waypoint(world_to_base([shut_x - 0.008, y, HOOK_TCP_Z + 0.07]), e, g, speed=0.015, label="lift"),
            Waypoint(HOME_POS, HOME_EULER, g, tol=0.015, label="home"),
        ]
    return plan


class FindSodaRules(TriedCountProgress):
    """The task's rules on top of a simulator binding, shared by the ManiSkill task and the PyBullet twin.

    A binding mixes this class in before its simulator base class and provides ``openings()``
    ((3,) how far each drawer is pulled out, metres), ``soda_position()`` ((3,) world position of
    the can's centre) and ``self.episode``.
    """

    PROGRESS_NAME = "drawers_opened"
    N_SEARCH = N_DRAWERS
    HOME_FINGER_QPOS = HOME_FINGER_QPOS
    FAILURE_NAME = "reopened_empty_drawer"
    MAX_EPISODE_STEPS = MAX_EPISODE_STEPS
    #: third-person camera (world frame) and its vertical field of view, the same in both
    #: simulators: above the cabinet's far side, looking down at a pulled-out drawer past the hand
    third_camera_eye = (0.25, -0.2, 0.7)
    third_camera_target = (-0.02, 0.0, 0.03)
    third_camera_fov = np.deg2rad(45)
    episode: FindSodaEpisode

    def openings(self) -> np.ndarray:  # pragma: no cover - provided by the simulator binding
        raise NotImplementedError

    def soda_position(self) -> np.ndarray:  # pragma: no cover - provided by the simulator binding
        raise NotImplementedError

    def definition_sample(self, rng: np.random.Generator, options: dict) -> FindSodaEpisode:
        return sample_episode(rng, options)

    def _reset_progress(self) -> None:
        self.status = np.zeros(N_DRAWERS, dtype=np.int64)
        self.reopened = False

    def _after_control_step(self) -> None:
        self.status, reopened = update_status(self.status, self.openings())
        self.reopened = self.reopened or reopened

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector(), "status": self.status.astype(np.float64),
                "reopened": np.array([float(self.reopened)])}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = FindSodaEpisode.from_vector(vecs["episode"])
        self.status = np.round(vecs["status"]).astype(np.int64)
        self.reopened = bool(vecs["reopened"][0] > 0.5)

    def visible_state(self) -> np.ndarray:
        """Drawer openings (3), the soda's position (3, zeros while unseen), its visibility flag (1), the cabinet's xy (2)."""
        ep, p = self.episode, self.soda_position()
        visible = soda_visible(p, ep)
        return np.concatenate([self.openings(), p if visible else np.zeros(3), [float(visible)],
                               [ep.front_x, ep.center_y]])

    def _evaluate_np(self) -> dict[str, Any]:
        return {"success": is_success(self.openings(), self.episode), "fail": bool(self.reopened)}

    def expert_plan(self, order: np.ndarray) -> list[Waypoint]:
        """The waypoint plan for this episode and search ``order``."""
        return expert_plan(self.episode, order)

    def privileged_info(self) -> dict[str, Any]:
        return {"soda": self.episode.soda, "status": self.status.tolist(), "reopened": self.reopened}


# ----------------------------------------------------------------------------- hiding and evidence
#: the reset option that sets the hidden variable
HIDDEN_KEY = "soda"
#: the hiding check is made at reset (``None``), not at a later stage of the expert's plan
HIDING_STAGE = None
#: the expert waypoint (label prefix) at whose end an attempt's outcome is in view: a drawer is
#: pulled out: the soda in it, or nothing
EVIDENCE_WAYPOINT = "pull drawer"

hidden_options, target_options = index_variable(HIDDEN_KEY, N_DRAWERS)
