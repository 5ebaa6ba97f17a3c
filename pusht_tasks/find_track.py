"""Find-Track: reach the goal through the one open track of three, never retrying a blocked one."""

from __future__ import annotations

import math

import numpy as np

from pusht_tasks.base_env import MemoryTEnv
from pusht_tasks.core import StaticBox, tee_polygons
from pusht_tasks.layout import origin_from_cog, sample_agent
from pusht_tasks.render import (LIGHT_GREEN, SLATE_GRAY, TRACK_FLOOR, WALL_GRAY, Scene,
                                StaticLayer, pusht_walls)

BAND_TOP, BAND_BOTTOM = 230.0, 300.0          # the wall band that the tracks cross
TRACKS = ((7.0, 163.0), (177.0, 333.0), (347.0, 504.0))  # x extents of the three tracks
DIVIDERS = ((163.0, 177.0), (333.0, 347.0))   # x extents of the walls between them
STOP_DEPTH = 4.0                              # thickness of the invisible stop at a blocked mouth
GOAL_CENTER = (256.0, 115.0)
GOAL_DRAW_RADIUS = 42.0
GOAL_RADIUS = 30.0       # success: the T's centre of gravity this close to the goal centre
TRY_MARGIN = 1.5         # a track is tried when the T's top reaches the band bottom (+ this)
TRY_INSET = 10.0         # ... with its centre of gravity this far inside the track's x extent
LEAVE_MARGIN = 60.0      # ... and left again once the T's top is this far below it


def _box(x0, y0, x1, y1):
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


class FindTrackEnv(MemoryTEnv):
    """Push the T to the goal through three identical tracks, two of them blocked
    (``MemoryT/FindTrack-v1``).

    Description
        Push-T dynamics with one T-block. A wall band across the workspace (y in [230, 300])
        is crossed by three identical tracks (x in [7, 163], [177, 333], [347, 504]); the goal
        region is above the band, the T starts below it. Two tracks, chosen at random, have
        elevated friction that blocks the T. The reference pusher is kinematic (it pushes with
        unbounded force), so no finite friction could stop the T; the blocking friction is
        therefore modelled as an invisible stop across the track's mouth that collides with the
        T only. The effect is the one a demonstrator sees: the T stalls at the entrance however
        hard it is pushed. As in the reference, walls and stops do not stop the pusher.
    Observation
        ``state``: ``[agent_x, agent_y, block_x, block_y, block_angle]``. Images show the band,
        the three (identical) tracks and the goal; never which track is open.
    Action
        Absolute pusher target ``(x, y)`` in [0, 512]^2, as Push-T.
    Hidden state
        Which track is open and which have been tried (``privileged_info()["open_track"]``,
        ``["tried"]``, ``["left"]``).
    Aliasing
        Failed attempts leave no trace. Take the T resting below the middle track's mouth: in
        history A nothing has been tried yet and the middle track is next, so the expert pushes
        up into it; in history B the middle track was just tried, stalled and the T was pushed
        back out, so the expert pushes sideways to another track. Same observation, different
        next action. ``tests/test_pusht_aliasing.py`` builds both.
    Success
        The T's centre of gravity within 30 px of the goal centre (terminating). A track counts
        as tried when the T's topmost point reaches the band bottom (within 1.5 px: the T
        touches the stop or enters the track) while its
        centre of gravity is below the band's top and within the track's x extent (inset by 10 px), and as left once the
        T has gone elsewhere (centre of gravity outside the track's x extent, or its topmost point
        60 px below the band); going on pushing at a mouth without leaving is the same try.
        Entering a tried track after leaving it terminates with
        ``info["failure"] == "retried_track"``. Reward: 1 on success.
    Randomization
        Open track ~ U{0, 1, 2}; T centre of gravity x ~ U(140, 372), y ~ U(398, 420), angle ~
        U(-pi, pi); pusher uniform in [40, 472] x [320, 490], clear of the T.
    Version
        v1: 600 steps (TimeLimit). v0 (superseded; registered for the results made with it):
        the same task with 450 steps, in which the expert's 95th-percentile episode (367 steps,
        both blocked tracks tried first) left a policy a fifth of the limit to recover in.
    Known limitation
        The kinematic pusher can squeeze the T through a stop (or a wall) by pushing it hard
        into it: an upright T driven straight up into a blocked mouth goes through a 4 px stop,
        and through a 70 px one when tilted (pymunk resolves the overlap towards the far side).
        The expert enters slowly and does not; a policy could, and would then reach the goal.
    """

    def __init__(self, *args, **kwargs):
        self._open = 0
        super().__init__(*args, **kwargs)

    def _static_boxes(self) -> list[StaticBox]:
        boxes = [StaticBox(_box(x0, BAND_TOP, x1, BAND_BOTTOM)) for x0, x1 in DIVIDERS]
        for i, (x0, x1) in enumerate(TRACKS):
            if i != self._open:
                boxes.append(StaticBox(_box(x0, BAND_BOTTOM - STOP_DEPTH, x1, BAND_BOTTOM),
                                       visible=False))
        return boxes

    def _scene_description(self) -> Scene:
        layers = pusht_walls()
        layers += [StaticLayer("poly", _box(x0, BAND_TOP, x1, BAND_BOTTOM), TRACK_FLOOR)
                   for x0, x1 in TRACKS]
        layers += [StaticLayer("poly", _box(x0, BAND_TOP, x1, BAND_BOTTOM), WALL_GRAY)
                   for x0, x1 in DIVIDERS]
        layers.append(StaticLayer("disc", (*GOAL_CENTER, GOAL_DRAW_RADIUS), LIGHT_GREEN))
        return Scene(statics=layers, block_colors=(SLATE_GRAY,))

    def _set_open(self, open_track: int) -> None:
        self._open = int(open_track)
        self.sim.statics = tuple(self._static_boxes())

    def _sample_initial(self):
        rng = self.np_random
        self._set_open(int(rng.integers(3)))
        c = np.array([rng.uniform(140.0, 372.0), rng.uniform(398.0, 420.0)])
        angle = rng.uniform(-np.pi, np.pi)
        agent = sample_agent(rng, [c], low=(40.0, 320.0), high=(472.0, 490.0))
        return agent, [origin_from_cog(c[0], c[1], angle)]

    def _reset_progress(self) -> None:
        self._tried = np.zeros(3, bool)
        self._left = np.zeros(3, bool)

    def block_top(self) -> float:
        """Smallest y of the T's outline (its point nearest the band)."""
        return min(y for part in tee_polygons(*self.sim.block_pose(0)) for _, y in part)

    def track_at_mouth(self) -> int | None:
        """Index of the track whose mouth the T is in (tried-zone test), else None."""
        cx, cy = self.sim.block_cog(0)
        # at (or in) a mouth from below; a T that has come out above the band is trying nothing
        if self.block_top() >= BAND_BOTTOM + TRY_MARGIN or cy < BAND_TOP:
            return None
        for i, (x0, x1) in enumerate(TRACKS):
            # a T straddling a divider is trying neither track
            if x0 + TRY_INSET <= cx <= x1 - TRY_INSET:
                return i
        return None

    def _update_task(self):
        failure = None
        top = self.block_top()
        i = self.track_at_mouth()
        if i is not None:
            if self._tried[i] and self._left[i]:
                failure = "retried_track"
            self._tried[i] = True
        cx, cy = self.sim.block_cog(0)
        for k in range(3):
            x0, x1 = TRACKS[k]
            if self._tried[k] and (top > BAND_BOTTOM + LEAVE_MARGIN or not x0 <= cx <= x1):
                self._left[k] = True
        success = math.hypot(cx - GOAL_CENTER[0], cy - GOAL_CENTER[1]) < GOAL_RADIUS
        return float(success), success and failure is None, failure

    memory_slices = {"tried": slice(1, 4)}  # the tracks tried

    def _hidden_vector(self) -> np.ndarray:
        return np.concatenate([[self._open], self._tried, self._left]).astype(np.float64)

    def _set_hidden_vector(self, vec: np.ndarray) -> None:
        self._set_open(int(vec[0]))
        self._tried = vec[1:4] > 0.5
        self._left = vec[4:7] > 0.5

    def _task_progress(self) -> dict:
        cx, cy = self.sim.block_cog(0)
        return {"tracks_tried": float(self._tried.sum()),
                "goal_distance": math.hypot(cx - GOAL_CENTER[0], cy - GOAL_CENTER[1])}

    def privileged_info(self) -> dict:
        return {"open_track": self._open, "tried": self._tried.copy(), "left": self._left.copy(),
                "tracks": np.array(TRACKS), "goal_center": np.array(GOAL_CENTER)}
