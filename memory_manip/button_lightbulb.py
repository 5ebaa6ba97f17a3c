"""Button-Lightbulb, simulator-free: layout, randomization, hidden variable, success and expert plan.

Three identical spring-loaded push buttons sit on a panel in front of the robot; three bulbs
stand behind them, one of them on a red base. A hidden one-to-one mapping wires each button to
one bulb: a bulb glows while its button is held down (momentary). The goal is to *activate* the
red-base bulb: hold its button down for :data:`ACTIVATE_STEPS` consecutive control steps
(a long press). A *probe* is a short press (the expert holds it for a few steps, far fewer than
:data:`ACTIVATE_STEPS`), so probing never activates anything.

The expert probes the buttons in a random order with short presses and lifts the hand after
each; when a probe lit a grey-base bulb it goes home and tries the next button; when a probe lit
the red-base bulb, it presses that button again and holds it (the activation). Pressing a button
again after its probe lit a grey-base bulb is the task's failure mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any
from itertools import permutations

import numpy as np

from memory_manip.common import DOWN, GRIPPER_CLOSED, TriedCountProgress, Waypoint, world_to_base

N_BUTTONS = 3
PITCH = 0.1  # button (and bulb) centre-to-centre distance along y
PANEL_HALF = (0.04, 0.15, 0.015)  # the panel the buttons sit on (its bottom on the table)
CAP_HALF = (0.016, 0.016, 0.008)  # a button's cap
CAP_REST_Z = 2 * PANEL_HALF[2] + CAP_HALF[2] + 0.006  # cap centre when released
TRAVEL = 0.012  # a cap goes down at most this far
PRESS_DEPTH = 0.005  # a button counts as pressed (its bulb lit) once pushed down this far
RELEASED_DEPTH = 0.002  # ... and as released once back within this
SPRING_STIFFNESS = 300.0  # N/m, pushes the cap back up
SPRING_DAMPING = 3.0
ACTIVATE_STEPS = 15  # success: the red bulb's button held pressed this many consecutive control steps
BULB_X_OFFSET = 0.16  # bulbs stand this far behind the buttons (+x)
BULB_BASE_RADIUS, BULB_BASE_HALF_H = 0.02, 0.02
BULB_RADIUS = 0.022
PANEL_X = 0.0  # nominal world x of the button row
JITTER = 0.02
MAX_EPISODE_STEPS = 350

HOME_FINGER_QPOS = 0.0  # the closed fingers press the buttons
HOME_POS = np.array([0.615, 0.0, 0.16])
HOME_EULER = DOWN.copy()
APPROACH_DZ = 0.04  # the hand hovers this far above a cap before pressing
PRESS_BELOW_TOP = 0.011  # press target: the fingertips this far below the cap's released top
PROBE_HOLD = 3  # the expert holds a probe this many steps at the bottom
PRESS_MAX_LAG = 0.006


@dataclass(frozen=True)
class ButtonLightbulbEpisode:
    """One episode's layout and hidden variable.

    Attributes
    ----------
    panel_x, center_y : world position of the button row (visible; the bulbs stand behind it).
    red : index (0, 1, 2 from -y to +y) of the bulb with the red base (visible).
    mapping : ``mapping[i]`` is the bulb wired to button ``i`` (a permutation; hidden).
    """

    panel_x: float
    center_y: float
    red: int
    mapping: tuple

    @property
    def target_button(self) -> int:
        """The button wired to the red-base bulb."""
        return int(list(self.mapping).index(self.red))

    def to_vector(self) -> np.ndarray:
        """Flat float vector for the simulator's saved state."""
        return np.array([self.panel_x, self.center_y, float(self.red), *map(float, self.mapping)])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "ButtonLightbulbEpisode":
        """Inverse of :meth:`to_vector`."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        return cls(float(v[0]), float(v[1]), int(round(v[2])), tuple(int(round(x)) for x in v[3:3 + N_BUTTONS]))


def sample_episode(rng: np.random.Generator, options: dict | None = None) -> ButtonLightbulbEpisode:
    """Draw a layout, the red bulb and the wiring.

    ``options["mapping"]`` (a permutation of ``0..2``) fixes the hidden wiring, ``options["red"]``
    the red bulb.
    """
    options = options or {}
    panel_x = PANEL_X + rng.uniform(-JITTER, JITTER)
    center_y = rng.uniform(-JITTER, JITTER)
    red = int(rng.integers(N_BUTTONS))
    mapping = tuple(int(i) for i in rng.permutation(N_BUTTONS))
    if options.get("red") is not None:
        red = int(options["red"])
        if not 0 <= red < N_BUTTONS:
            raise ValueError(f"options['red'] must be in 0..{N_BUTTONS - 1}, got {red}")
    if options.get("mapping") is not None:
        mapping = tuple(int(i) for i in options["mapping"])
        if sorted(mapping) != list(range(N_BUTTONS)):
            raise ValueError(f"options['mapping'] must be a permutation of 0..{N_BUTTONS - 1}, got {mapping}")
    return ButtonLightbulbEpisode(panel_x, center_y, red, mapping)


def button_xy(ep: ButtonLightbulbEpisode, k: int) -> np.ndarray:
    """World xy of button ``k``."""
    return np.array([ep.panel_x, ep.center_y + (k - (N_BUTTONS - 1) / 2) * PITCH])


def bulb_xy(ep: ButtonLightbulbEpisode, j: int) -> np.ndarray:
    """World xy of bulb ``j`` (bulb ``j`` stands behind button ``j``; the wiring is not positional)."""
    return button_xy(ep, j) + np.array([BULB_X_OFFSET, 0.0])


def lit_bulbs(ep: ButtonLightbulbEpisode, depressions: np.ndarray) -> np.ndarray:
    """(N_BUTTONS,) bool: bulb ``j`` glows while the button wired to it is pressed."""
    lit = np.zeros(N_BUTTONS, dtype=bool)
    for i, d in enumerate(np.asarray(depressions)):
        if d >= PRESS_DEPTH:
            lit[ep.mapping[i]] = True
    return lit


# ----------------------------------------------------------------------------- task progress
#: button status values kept in the task progress
UNTOUCHED, DOWN_FIRST, PROBED = 0, 1, 2


def update_progress(status: np.ndarray, held: np.ndarray, ep: ButtonLightbulbEpisode,
                    depressions: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Advance button statuses and press counters by one control step.

    Returns the new status, the new count of consecutive pressed steps per button, and whether a
    button whose probe lit a grey-base bulb was pressed again (the failure).
    """
    status = np.asarray(status, dtype=np.int64).copy()
    held = np.asarray(held, dtype=np.int64).copy()
    repressed = False
    for i, d in enumerate(np.asarray(depressions)):
        pressed = d >= PRESS_DEPTH
        held[i] = held[i] + 1 if pressed else 0
        if pressed and status[i] == UNTOUCHED:
            status[i] = DOWN_FIRST
        elif pressed and status[i] == PROBED and i != ep.target_button:
            repressed = True
        elif status[i] == DOWN_FIRST and d <= RELEASED_DEPTH:
            status[i] = PROBED
    return status, held, repressed


def is_success(ep: ButtonLightbulbEpisode, held: np.ndarray) -> bool:
    """The red bulb's button has been held down for :data:`ACTIVATE_STEPS` consecutive steps."""
    return bool(np.asarray(held)[ep.target_button] >= ACTIVATE_STEPS)


def expert_plan(ep: ButtonLightbulbEpisode, order: np.ndarray) -> list[Waypoint]:
    """Waypoints (base frame): probe the buttons in ``order``; long-press the one that lit the red bulb."""
    plan: list[Waypoint] = []
    e, g = DOWN, GRIPPER_CLOSED
    cap_top = CAP_REST_Z + CAP_HALF[2]
    for k in order:
        k = int(k)
        xy = button_xy(ep, k)
        above = world_to_base([*xy, cap_top + APPROACH_DZ])
        press = world_to_base([*xy, cap_top - PRESS_BELOW_TOP])
        plan += [
            Waypoint(above, e, g, tol=0.006, label=f"above button {k}"),
            Waypoint(press, e, g, speed=0.005, tol=0.003, max_steps=14, hold=PROBE_HOLD, max_lag=PRESS_MAX_LAG,
                     label=f"probe button {k}"),
            Waypoint(above, e, g, speed=0.01, tol=0.006, label=f"release button {k}"),
        ]
        if k == ep.target_button:
            plan += [
                Waypoint(press, e, g, speed=0.005, tol=0.003, max_steps=14, hold=ACTIVATE_STEPS + 10,
                         max_lag=PRESS_MAX_LAG, label=f"activate button {k}"),
                # if the guard stopped the press short (the hand lagging on the way down), finish
                # it and hold: the press target is within the cap's travel, so no force builds up
                Waypoint(press, e, g, speed=0.005, tol=1.0, hold=ACTIVATE_STEPS + 5, label=f"hold button {k}"),
            ]
            break
        plan += [Waypoint(HOME_POS, HOME_EULER, g, tol=0.015, label="home")]
    return plan


class ButtonLightbulbRules(TriedCountProgress):
    """The task's rules on top of a simulator binding, shared by the ManiSkill task and the PyBullet twin.

    A binding mixes this class in before its simulator base class and provides
    ``depressions()`` (how far each button is pushed down, metres) and ``self.episode``; this
    class keeps the task progress, the visible state, success and failure, and the expert's plan.
    """

    PROGRESS_NAME = "buttons_probed"
    N_SEARCH = N_BUTTONS
    HOME_FINGER_QPOS = HOME_FINGER_QPOS
    FAILURE_NAME = "repressed_wrong_button"
    MAX_EPISODE_STEPS = MAX_EPISODE_STEPS
    #: third-person camera (world frame) and its vertical field of view, the same in both
    #: simulators: in front of the bulbs
    third_camera_eye = (0.5, 0.0, 0.35)
    third_camera_target = (0.06, 0.0, 0.03)
    third_camera_fov = np.deg2rad(45)
    episode: ButtonLightbulbEpisode

    def depressions(self) -> np.ndarray:  # pragma: no cover - provided by the simulator binding
        raise NotImplementedError

    def definition_sample(self, rng: np.random.Generator, options: dict) -> ButtonLightbulbEpisode:
        return sample_episode(rng, options)

    def _reset_progress(self) -> None:
        self.status = np.zeros(N_BUTTONS, dtype=np.int64)
        self.held = np.zeros(N_BUTTONS, dtype=np.int64)
        self.repressed = False

    def _after_control_step(self) -> None:
        self.status, self.held, repressed = update_progress(self.status, self.held, self.episode, self.depressions())
        self.repressed = self.repressed or repressed

    @staticmethod
    def derived_memory_targets(task: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """What the decision after a probe turns on, from rows of the task state (``status``,
        ``episode``): ``known_wrong`` (S, 3), the buttons whose probe lit a grey-base bulb so far
        (never to be pressed again), and ``red_found`` (S, 1), the red bulb's button probed. The
        status says which buttons were probed, not what their bulbs showed: these do."""
        target = np.array([ButtonLightbulbEpisode.from_vector(v).target_button for v in task["episode"]])
        probed = np.round(task["status"]) == PROBED
        is_target = np.arange(N_BUTTONS)[None] == target[:, None]
        return {"known_wrong": (probed & ~is_target).astype(np.float64),
                "red_found": (probed & is_target).any(1, keepdims=True).astype(np.float64)}

    def _task_vectors(self) -> dict[str, np.ndarray]:
        return {"episode": self.episode.to_vector(), "status": self.status.astype(np.float64),
                "held": self.held.astype(np.float64), "repressed": np.array([float(self.repressed)])}

    def _set_task_vectors(self, vecs: dict[str, np.ndarray]) -> None:
        self.episode = ButtonLightbulbEpisode.from_vector(vecs["episode"])
        self.status = np.round(vecs["status"]).astype(np.int64)
        self.held = np.round(vecs["held"]).astype(np.int64)
        self.repressed = bool(vecs["repressed"][0] > 0.5)

    def lit(self) -> np.ndarray:
        """(3,) bool: which bulbs glow."""
        return lit_bulbs(self.episode, self.depressions())

    def visible_state(self) -> np.ndarray:
        """Depressions (3), lit bulbs (3), red-base one-hot (3), panel xy (2)."""
        ep = self.episode
        red = np.zeros(N_BUTTONS)
        red[ep.red] = 1.0
        return np.concatenate([self.depressions(), self.lit().astype(np.float64), red, [ep.panel_x, ep.center_y]])

    def _evaluate_np(self) -> dict[str, Any]:
        return {"success": is_success(self.episode, self.held), "fail": bool(self.repressed)}

    def expert_plan(self, order: np.ndarray) -> list[Waypoint]:
        """The waypoint plan for this episode and search ``order``."""
        return expert_plan(self.episode, order)

    def privileged_info(self) -> dict[str, Any]:
        return {"mapping": list(self.episode.mapping), "target_button": self.episode.target_button,
                "status": self.status.tolist(), "held": self.held.tolist(), "repressed": self.repressed}


# ----------------------------------------------------------------------------- hiding and evidence
#: the reset option that sets the hidden variable
HIDDEN_KEY = "mapping"
#: the hiding check is made at reset (``None``), not at a later stage of the expert's plan
HIDING_STAGE = None
#: the expert waypoint (label prefix) at whose end an attempt's outcome is in view: the probed
#: button is held down and the bulb wired to it glows, the red-base one or a grey-base one
EVIDENCE_WAYPOINT = "probe button"


def hidden_options(ep=None) -> list[dict]:
    """Reset options for every wiring (all 6 permutations; the red base stays the seed's)."""
    return [{HIDDEN_KEY: list(m)} for m in permutations(range(N_BUTTONS))]


def target_options(ep: ButtonLightbulbEpisode, k: int) -> dict:
    """Reset options under which button ``k`` is wired to the red-base bulb (the others in order)."""
    others = [j for j in range(N_BUTTONS) if j != ep.red]
    mapping = [0] * N_BUTTONS
    mapping[k] = ep.red
    for i, b in zip([i for i in range(N_BUTTONS) if i != k], others):
        mapping[i] = b
    return {HIDDEN_KEY: mapping}
