"""The per-task scripted experts, on the closed-loop
:class:`~pusht_tasks.experts.controller.PushController`.

They behave like a careful human demonstrator who cannot see the hidden variable but remembers
what they did: Multi-Goals visits the regions in a random order and puts the T in the middle of
each; Swap parks the red block in the buffer, moves the purple one, then the red one;
Find-Track tries the tracks in a random order, pushes into a blocked one until the T visibly
stalls, pushes the T back out and never tries that track again. The privileged state is used
for what a demonstrator would know from memory or from looking (which regions are done, where
the blocks started) and, in Find-Track, only to make the attempt order honest: the expert plans
as if every track were open and reacts to the stall.

A task expert only says what to do next (a block, a target, a cost to lower); the controller
does the pushing, deciding afresh at every step from what it sees, so that the demonstrations
are a function of the scene and the task memory (learnable), and execution errors get corrected
(``benchmarks/expert_quality.py`` measures both).

Randomness: each episode's choices (the visit or attempt order) come from a generator seeded with
``reset(seed=...)`` or, by default, with a hash of the env's state at the first ``act`` of the
episode, so the same env seed gives the same demonstration. The pushes themselves are not random.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from pusht_tasks.core import AGENT_RADIUS, PUSHT_GOAL_POSE, tee_cog, tee_coverage, tee_polygons
from pusht_tasks.experts.controller import PushController
from pusht_tasks.experts.costs import cog_distance_cost, wall_penalty


class _Expert:
    """Shared episode bookkeeping: seeding, the sub-goal, the push controller.

    A task expert says what to do next (:meth:`_subgoal`: which block, towards where, and a key
    that changes when the sub-goal does) and what counts as better (:meth:`_cost`); the
    :class:`~pusht_tasks.experts.controller.PushController` does the pushing, closed loop.
    """

    #: push speeds of the controller: the position tasks need no fine pushes (their tolerances are
    #: 12-30 px), Push-T does (coverage > 0.95 is a few px and degrees)
    controller_kwargs = {"push_speed": (5.0, 18.0), "slow_below": 20.0, "horizon": 8}

    def __init__(self, env):
        self.env = env.unwrapped
        self._seed = None
        self._needs_init = True
        self._last_elapsed = -1
        self._goal = None

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (call after ``env.reset``); ``seed`` fixes the expert's choices."""
        self._seed = seed
        self._needs_init = True

    def rebind(self, env) -> None:
        """Continue this expert's episode, with its task memory, on ``env`` (another env whose
        state was set with ``set_state``). Used to show aliasing: same observation, other
        memory. The controller's current contact is forgotten, so that what differs between
        two rebound experts is only what they remember of the task."""
        self.env = env.unwrapped
        self._last_elapsed = self.env._elapsed
        self.controller.reset()
        self._goal = None

    def _begin(self) -> None:
        u = self.env
        seed = self._seed
        if seed is None:
            seed = zlib.crc32(np.ascontiguousarray(u.get_state()).tobytes())
        self.rng = np.random.default_rng(seed)
        self._goal = None
        # the task's memory first: the controller's walls may depend on it (Find-Track's stops
        # found by trying), and must not be the last episode's
        self._init_task()
        self.controller = PushController(u.n_blocks, self._planner_statics(),
                                         **self.controller_kwargs)
        self._needs_init = False

    def _planner_statics(self):
        return self.env.sim.statics

    def _init_task(self) -> None:
        """Per-episode plan (override)."""

    def _subgoal(self):
        """``(block, target_xy, key)`` to work on now (override); a new key resets the contact."""
        raise NotImplementedError

    def _cost(self, block, target):
        return cog_distance_cost(block, target)

    def act(self, obs, info) -> np.ndarray:
        """Next pusher target for the current env state."""
        u = self.env
        if self._needs_init or u._elapsed < self._last_elapsed or (
                u._elapsed == 0 and self._last_elapsed != 0):
            self._begin()
        self._last_elapsed = u._elapsed
        block, target, key = self._subgoal()
        if key != self._goal:
            self._goal = key
            self.controller.reset()
        return self.controller.act(u.sim.physical_state(), block, self._cost(block, target))


#: Multi-Goals: once a region counts as done (the T's centre of gravity within 30 px of its
#: centre), the expert goes on pushing towards the centre until the T is this close, as a person
#: would put it in the middle rather than on the line. Stopping on the line (the earlier expert:
#: median depth 24.5 px, 90th percentile 28.9 px) taught policies to stop a few px short as often
#: as not, and a region left short is a region that must be visited again.
SETTLE_RADIUS = 12.0
SETTLE_STEPS = 30  # ... or for at most this many steps after the region became done


class MultiGoalsExpert(_Expert):
    """Visits the three regions in a random order, each once, pushing the T well inside."""

    settle_radius = SETTLE_RADIUS

    def _init_task(self) -> None:
        self.order = [int(i) for i in self.rng.permutation(3)]
        self._done_at: dict[int, int] = {}  # region -> step it became done
        self._settled: set[int] = set()

    def _settling(self, i: int, center) -> bool:
        """Whether region ``i`` (done, not yet settled) still wants pushing towards its centre."""
        u = self.env
        t0 = self._done_at.setdefault(i, u._elapsed)
        cx, cy = u.sim.block_cog(0)
        return (math.hypot(cx - center[0], cy - center[1]) > self.settle_radius
                and u._elapsed - t0 < SETTLE_STEPS)

    def _subgoal(self):
        p = self.env.privileged_info()
        for i in self.order:
            center = p["region_centers"][i]
            if not p["done"][i]:
                return 0, center, i
            if i not in self._settled:
                if self._settling(i, center):
                    return 0, center, i  # same key: the push under way goes on
                self._settled.add(i)
        return 0, p["region_centers"][self.order[-1]], -1

    def _cost(self, block, target):
        base = cog_distance_cost(block, target)
        p = self.env.privileged_info()
        # a finished region that the T has left must not be entered again (the task's failure);
        # the one it is still in can be left in any direction
        done = [c for c, dn, lf in zip(p["region_centers"], p["done"], p["left"])
                if dn and lf and math.hypot(c[0] - target[0], c[1] - target[1]) > 1e-6]

        def cost(sim, start):
            return base(sim, start)

        def path(sim):
            cx, cy = sim.block_cog(0)
            return sum(1000.0 for x, y in done if math.hypot(cx - x, cy - y) < 45.0)

        cost.path = path
        return cost


class SwapExpert(_Expert):
    """Parks the red block in the buffer, brings purple to red's start, then red to purple's."""

    def _init_task(self) -> None:
        self.phase = 0

    def _subgoal(self):
        u = self.env
        p = u.privileged_info()
        t = p["targets"]
        buf = p["buffer_center"]
        err = p["errors"]
        red = np.array(u.sim.block_cog(0))
        if self.phase == 0 and math.hypot(*(red - buf)) < 25.0:
            self.phase = 1
        if self.phase == 1 and err[1] < 12.0:
            self.phase = 2
        if self.phase == 0:
            return 0, buf, 0
        if self.phase == 1:
            return 1, t[1], 1
        # purple may have been nudged: fix it first, finish with red
        if err[1] > 20.0:
            return 1, t[1], 3
        return 0, t[0], 2


FIND_TRACK_WALL_MARGIN = 6.0
#: Find-Track staging and entering: cost per radian of the bar's tilt from horizontal
TRACK_ANGLE_WEIGHT = 60.0


class FindTrackExpert(_Expert):
    """Tries the tracks in a random order; backs out of a blocked one and never retries it.

    It enters a track slowly: a fast push into a blocked mouth presses the T into the stop and
    the walls beside it (the pusher is kinematic), which can squeeze it through them."""

    STAGE_Y = 402.0
    ENTER_SPEED = (4.0, 7.0)

    def _subgoal(self):
        block, target, key = self._find_subgoal()
        entering = isinstance(key, tuple) and key[0] == "enter"
        self.controller.push_speed = (self.ENTER_SPEED if entering
                                      else self.controller_kwargs["push_speed"])
        return block, target, key

    def _planner_statics(self):
        # plan as if every untried track were open: the expert learns that a track is blocked
        # by trying it, and from then on knows where its stop is
        from pusht_tasks.find_track import BAND_BOTTOM, STOP_DEPTH, TRACKS, StaticBox, _box

        boxes = [b for b in self.env.sim.statics if b.visible]
        for i in sorted(getattr(self, "_known_blocked", ())):
            x0, x1 = TRACKS[i]
            boxes.append(StaticBox(_box(x0, BAND_BOTTOM - STOP_DEPTH, x1, BAND_BOTTOM), False))
        return boxes

    def _init_task(self) -> None:
        self._known_blocked: set = set()
        self.order = [int(i) for i in self.rng.permutation(3)]
        self.k = 0           # index into order
        self.phase = "stage"  # stage -> enter -> (blocked: back to stage of the next) / goal
        self._stall = 0
        self._prev_cog = None

    def _cost(self, block, target):
        from pusht_tasks.find_track import BAND_BOTTOM

        # the outer tracks run along the side walls (a T in one is 20-35 px from the wall)
        base = cog_distance_cost(block, target, side_wall_margin=FIND_TRACK_WALL_MARGIN)
        phase, tx = self.phase, target[0]
        # while staging keep well clear of every mouth: the model lacks the stops not yet found
        margin = 3.0 if phase == "enter" else 12.0
        # the mouth the T is at now (just tried, or being entered) is no obstacle
        allowed = {self._mouth(self.env.sim, margin)}
        if phase == "enter":
            allowed.add(self.order[self.k])

        def mouth_penalty(sim):
            # touching any other track's mouth on the way would count as trying it
            j = self._mouth(sim, margin)
            return 500.0 if j is not None and j not in allowed else 0.0

        def cost(sim, start):
            c = base(sim, start)
            if phase in ("stage", "enter"):
                # the bar across the track (120 px of its 156), not the T's diagonal (153)
                a = sim.block_pose(0)[2]
                c += TRACK_ANGLE_WEIGHT * abs((a + math.pi / 2) % math.pi - math.pi / 2)
            if phase == "enter":
                # go straight in: sideways drift would carry the T to a neighbouring mouth
                c += 3.0 * abs(sim.block_cog(0)[0] - tx)
            elif phase == "stage" and self._top(sim) < BAND_BOTTOM + 8.0:
                c += 500.0  # end staged clear of the band
            return c

        cost.path = mouth_penalty
        return cost

    def _touching(self) -> bool:
        """Whether the pusher touches the T (distance to its outline below 1.5 px)."""
        sim = self.env.sim
        ax, ay = sim.agent.position
        best = math.inf
        for part in tee_polygons(*sim.block_pose(0)):
            for k in range(4):
                (x0, y0), (x1, y1) = part[k - 1], part[k]
                ex, ey = x1 - x0, y1 - y0
                t = min(max(((ax - x0) * ex + (ay - y0) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
                best = min(best, math.hypot(ax - x0 - t * ex, ay - y0 - t * ey))
        return best < AGENT_RADIUS + 1.5

    @staticmethod
    def _top(sim):
        return min(y for part in tee_polygons(*sim.block_pose(0)) for _, y in part)

    def _mouth(self, sim, margin: float = 3.0):
        from pusht_tasks.find_track import BAND_BOTTOM, BAND_TOP, TRACKS, TRY_INSET

        cx, cy = sim.block_cog(0)
        if self._top(sim) >= BAND_BOTTOM + margin or cy < BAND_TOP:
            return None
        for i, (x0, x1) in enumerate(TRACKS):
            if x0 + TRY_INSET - 5.0 <= cx <= x1 - TRY_INSET + 5.0:
                return i
        return None

    def _track_x(self, i):
        x0, x1 = self.env.privileged_info()["tracks"][i]
        return 0.5 * (x0 + x1)

    def _find_subgoal(self):
        from pusht_tasks.find_track import BAND_BOTTOM, BAND_TOP, GOAL_CENTER

        u = self.env
        cx, cy = u.sim.block_cog(0)
        i = self.order[self.k]
        tx = self._track_x(i)
        if self.phase == "stage":
            tilt = abs((u.sim.block_pose(0)[2] + math.pi / 2) % math.pi - math.pi / 2)
            if abs(cx - tx) < 18.0 and abs(cy - self.STAGE_Y) < 25.0 and tilt < 0.4 \
                    and u.block_top() > BAND_BOTTOM + 20.0:
                self.phase = "enter"
                self._stall = 0
                self._prev_cog = (cx, cy)
            else:
                return 0, (tx, self.STAGE_Y), ("stage", i)
        if self.phase == "enter":
            if cy < BAND_TOP:
                self.phase = "goal"
            else:
                rise = self._prev_cog[1] - cy
                self._prev_cog = (cx, cy)
                # the visible failure: pressed against a blocked mouth, the T does not rise
                pressed = (i != u.privileged_info()["open_track"]
                           and u.block_top() < BAND_BOTTOM + 4.0 and self._touching())
                self._stall = self._stall + 1 if (pressed and rise < 1.0) else 0
                if self._stall >= 1:
                    # now known blocked: plan the way out with its stop in the model
                    self._known_blocked.add(i)
                    self.controller.set_statics(self._planner_statics())
                    self.k += 1
                    self.phase = "stage"
                    return self._find_subgoal()
                return 0, (tx, BAND_TOP - 40.0), ("enter", i)
        return 0, GOAL_CENTER, "goal"


#: Push-T cost: px of centre-of-gravity error plus this many px per radian of angle error. At
#: 100 a push far from the T's centre turns it enough to pay for the translation it costs.
ANGLE_WEIGHT = 100.0


class PushTExpert(_Expert):
    """Pushes the T onto the Push-T goal pose, finishing on the coverage itself."""

    controller_kwargs = {"push_speed": (2.5, 14.0), "slow_below": 40.0}

    def _subgoal(self):
        gx, gy = tee_cog(*PUSHT_GOAL_POSE)
        return 0, (gx, gy), "goal"

    def _cost(self, block, target):
        goal = PUSHT_GOAL_POSE

        def cost(sim, start):
            x, y, a = sim.block_pose(0)
            cx, cy = sim.block_cog(0)
            da = (a - goal[2] + math.pi) % (2 * math.pi) - math.pi
            pose = math.hypot(cx - target[0], cy - target[1]) + ANGLE_WEIGHT * abs(da) \
                + wall_penalty(sim, 0)
            if pose < 40.0:
                # near the goal the coverage itself is what counts (scaled to meet the pose
                # cost where the two are about equal, so the cost has no jump there)
                return min(pose, (1.0 - tee_coverage((x, y, a), goal)) * 40.0 / 0.3)
            return pose

        return cost


_EXPERTS = {
    "PushTEnv": PushTExpert,
    "MultiGoalsEnv": MultiGoalsExpert,
    "SwapDirectEnv": SwapExpert,
    "SwapShuffleEnv": SwapExpert,
    "FindTrackEnv": FindTrackExpert,
}


def make_expert(env):
    """The scripted expert for ``env`` (any Memory-T-Bench env, wrapped or not)."""
    name = type(env.unwrapped).__name__
    if name not in _EXPERTS:
        raise ValueError(f"no Memory-T-Bench expert for {name}; make the env with "
                         "pusht_tasks.make_env")
    return _EXPERTS[name](env)
