"""The per-task scripted experts, built on :class:`~pusht_tasks.experts.planner.PushPlanner`.

They behave like a careful human demonstrator who cannot see the hidden variable but remembers
what they did: Multi-Goals visits the regions in a random order and puts the T in the middle of
each; Swap parks the red block in the
buffer, moves the purple one, then the red one; Find-Track tries the tracks in a random order,
pushes into a blocked one until the T visibly stalls, pushes the T back out and never tries that
track again. The privileged state is used for what a demonstrator would know from memory or from
looking (which regions are done, where the blocks started) and, in Find-Track, only to make the
attempt order honest: the expert plans as if every track were open and reacts to the stall.

Randomness: each episode's choices (the visit or attempt order) come from a generator seeded with
``reset(seed=...)`` or, by default, with a hash of the env's state at the first ``act`` of the
episode, so the same env seed gives the same demonstration. The pushes themselves are not random:
the planner searches a fixed candidate set, so the same situation gets the same push.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from pusht_tasks.core import AGENT_RADIUS, PUSHT_GOAL_POSE, tee_cog, tee_coverage, tee_polygons
from pusht_tasks.experts.planner import PushPlanner, cog_distance_cost

STUCK_MARGIN = 1.0  # a replan whose cost fell by less than this since the last one is "stuck"
MAX_PUSH_STEPS = 30  # a closed-loop push replans after this many push steps at the latest


class _Expert:
    """Shared episode bookkeeping: seeding, the action queue, sub-goal driven replanning.

    ``closed_loop_push`` (the default): a planned push is executed as planned, then goes on
    while a short lookahead says it still lowers the cost, so that most pushes end where pushing
    stops paying (visible) rather than after the planned step count (not visible). False gives
    the earlier expert, which always stopped at the planned count.
    """

    closed_loop_push = True

    def __init__(self, env):
        self.env = env.unwrapped
        self._seed = None
        self._queue: list = []
        self._push = None     # the push being executed (closed loop once its queue is empty)
        self._pushed = 0      # push steps done on it
        self._needs_init = True
        self._last_elapsed = -1

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (call after ``env.reset``); ``seed`` fixes the expert's choices."""
        self._seed = seed
        self._needs_init = True
        self._queue = []

    def rebind(self, env) -> None:
        """Continue this expert's episode, with its memory, on ``env`` (another env whose state
        was set with ``set_state``). Used to show aliasing: same observation, other memory."""
        self.env = env.unwrapped
        self._last_elapsed = self.env._elapsed
        self._queue = []
        self._push = None
        self._goal = None

    def _begin(self) -> None:
        u = self.env
        seed = self._seed
        if seed is None:
            seed = zlib.crc32(np.ascontiguousarray(u.get_state()).tobytes())
        self.rng = np.random.default_rng(seed)
        self.planner = PushPlanner(u.n_blocks, self._planner_statics())
        self._queue = []
        self._push = None
        self._goal = None
        self._plan_start_cost = None
        self._init_task()
        self._needs_init = False

    def _planner_statics(self):
        return self.env.sim.statics

    def _init_task(self) -> None:
        """Per-episode plan (override)."""

    def _subgoal(self):
        """``(block, target_xy, key)`` to work on now (override); key changes force a replan."""
        raise NotImplementedError

    def _cost(self, block, target):
        return cog_distance_cost(block, target)

    def _plan_kwargs(self, distance: float) -> dict:
        """Sampling settings for the planner at this distance to the sub-goal."""
        speeds = (4.0, 8.0, 14.0) if distance < 60 else (8.0, 14.0, 22.0)
        return {"speeds": speeds}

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
            self._queue = []
            self._push = None
            self._plan_start_cost = None
        if not self._queue and self._push is not None:
            # pushing, closed loop: go on while it still pays (see PushPlanner.push_continues)
            nxt = None
            if self._pushed < MAX_PUSH_STEPS:
                nxt = self.planner.push_continues(u.sim.physical_state(), self._push,
                                                  self._pushed, self._cost(block, target))
            if nxt is not None:
                self._pushed += 1
                return np.array(nxt, dtype=np.float32)
            self._push = None
        if not self._queue:
            state = u.sim.physical_state()
            cx, cy = u.sim.block_cog(block)
            d = math.hypot(target[0] - cx, target[1] - cy)
            goal_dir = math.atan2(target[1] - cy, target[0] - cx)
            cost = self._cost(block, target)
            now = self.planner.rollout(state, [], cost)
            # the same situation gets the same push (fixed candidates), unless the last push for
            # this goal made no progress: then, like a person trying something else, a fresh draw
            stuck = self._plan_start_cost is not None and now > self._plan_start_cost - STUCK_MARGIN
            acts, _ = self.planner.plan(state, block, goal_dir, cost,
                                        rng=self.rng if stuck else None, **self._plan_kwargs(d))
            self._plan_start_cost = now
            self._queue = list(acts)
            if self.closed_loop_push:
                self._push = self.planner.last_push
                self._pushed = self._push.steps
        return np.array(self._queue.pop(0), dtype=np.float32)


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
        # the region being settled is the target, not an obstacle
        done = [c for c, dn in zip(p["region_centers"], p["done"])
                if dn and math.hypot(c[0] - target[0], c[1] - target[1]) > 1e-6]

        def cost(sim, start):
            c = base(sim, start)
            cx, cy = sim.block_cog(0)
            # never end a push back inside (or brushing) a finished region
            for x, y in done:
                if math.hypot(cx - x, cy - y) < 45.0:
                    c += 1000.0
            return c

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


class FindTrackExpert(_Expert):
    """Tries the tracks in a random order; backs out of a blocked one and never retries it.

    Pushes stop at their planned step count: pushed on closed loop, the T slid into a blocked
    mouth it had already tried in 2 of 12 episodes (seeds 0-11)."""

    closed_loop_push = False

    STAGE_Y = 402.0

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
        self.planner = PushPlanner(self.env.n_blocks, self._planner_statics())
        self.order = [int(i) for i in self.rng.permutation(3)]
        self.k = 0           # index into order
        self.phase = "stage"  # stage -> enter -> (blocked: back to stage of the next) / goal
        self._stall = 0
        self._prev_cog = None

    def _cost(self, block, target):
        from pusht_tasks.find_track import BAND_BOTTOM, TRACKS, TRY_INSET

        base = cog_distance_cost(block, target)
        phase, tx = self.phase, target[0]
        allowed = {self._mouth(self.env.sim)}
        if phase == "enter":
            allowed.add(self.order[self.k])
        # while staging keep well clear of every mouth: the model lacks the stops not yet found
        margin = 3.0 if phase == "enter" else 12.0

        def mouth_penalty(sim):
            # touching any other track's mouth on the way would count as trying it
            j = self._mouth(sim, margin)
            return 500.0 if j is not None and j not in allowed else 0.0

        def cost(sim, start):
            c = base(sim, start)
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

    def _subgoal(self):
        from pusht_tasks.find_track import BAND_BOTTOM, BAND_TOP, GOAL_CENTER

        u = self.env
        cx, cy = u.sim.block_cog(0)
        i = self.order[self.k]
        tx = self._track_x(i)
        if self.phase == "stage":
            if abs(cx - tx) < 14.0 and abs(cy - self.STAGE_Y) < 18.0 \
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
                    self.planner = PushPlanner(u.n_blocks, self._planner_statics())
                    self.k += 1
                    self.phase = "stage"
                    return self._subgoal()
                return 0, (tx, BAND_TOP - 40.0), ("enter", i)
        return 0, GOAL_CENTER, "goal"


class PushTExpert(_Expert):
    """Pushes the T onto the Push-T goal pose, finishing on the coverage itself."""

    def _subgoal(self):
        gx, gy = tee_cog(*PUSHT_GOAL_POSE)
        return 0, (gx, gy), "goal"

    def _plan_kwargs(self, distance: float) -> dict:
        u = self.env
        x, y, a = u.sim.block_pose(0)
        da = abs((a - PUSHT_GOAL_POSE[2] + math.pi) % (2 * math.pi) - math.pi)
        if distance + 60.0 * da < 40.0:
            # fine alignment: many small pushes from every side, offsets to turn the T
            return {"n_samples": 64, "speeds": (2.0, 4.0, 8.0), "pushes": (2, 3, 5),
                    "spread": math.pi, "offsets": (-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0),
                    "time_cost": 0.05}
        return {"n_samples": 48, "speeds": (6.0, 12.0, 20.0),
                "offsets": (-45.0, -25.0, -10.0, 0.0, 10.0, 25.0, 45.0)}

    def _cost(self, block, target):
        goal = PUSHT_GOAL_POSE

        def cost(sim, start):
            x, y, a = sim.block_pose(0)
            cx, cy = sim.block_cog(0)
            da = (a - goal[2] + math.pi) % (2 * math.pi) - math.pi
            pose = math.hypot(cx - target[0], cy - target[1]) + 60.0 * abs(da)
            if pose < 40.0:
                return 200.0 * (1.0 - tee_coverage((x, y, a), goal))
            return pose + 20.0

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
