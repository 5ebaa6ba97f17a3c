"""A closed-loop push controller for the T: the experts' motor skill.

It behaves like a careful human operator. At every control step it looks at the scene (pusher,
blocks) and decides where to push from, using a local model of what a push does; it keeps pushing
from the same place while that still pays (hysteresis), walks the pusher round the block with
real clearance when it has to change sides, and commands targets that move smoothly, a bounded
distance ahead of the pusher. Nothing in it is random and nothing is planned open loop, so the
same scene (and the same current contact) always gives the same command, and an executed command
that was off by a few pixels is corrected at the next step instead of compounding.

The push model. Contacts are frictionless and the block's velocity is wiped at every substep
(``space.damping = 0``, see :mod:`pusht_tasks.core`), so a pusher in contact at body point ``p``
with inward edge normal ``n`` moves the block such that the contact point follows the pusher
along ``n``: the minimal-norm impulse gives a centre-of-gravity displacement ``delta / (1 + l^2 / I)``
along ``n`` and a rotation ``delta l / (I + l^2)`` for a normal push of ``delta``, with the lever
``l = (p - cog) x n`` and the reference's moment of inertia ``I = 3000`` (mass 1). The controller
scores a fixed set of contacts on the T's outline by the cost they remove per step of time
(travel included), picks the best, and switches only when another is clearly better.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from pusht_tasks.core import AGENT_RADIUS, TEE_COG, WORKSPACE, Sim, StaticBox, tee_polygons

#: The reference's moment of inertia of the T (twice the bar's about the body origin; mass 1).
TEE_INERTIA = 3000.0
#: Inner edge of the boundary walls (segments at 5 / 506 px of radius 2).
WALL_LO, WALL_HI = 7.0, 504.0

TRAVEL_SPEED = 20.0     # px/step the pusher walks round a block (carrot at twice that)
MAX_LEAD = 40.0         # bound on how far a target may lead the pusher
NODE_CLEARANCE = AGENT_RADIUS + 10.0   # detour corners this far out from the T's rectangles
PATH_CLEARANCE = AGENT_RADIUS + 3.0    # a travel segment may pass this close to a rectangle
APPROACH_GAP = 12.0     # the pusher lines up this far behind the contact before pushing in
SWITCH_STEPS = 3.0      # steps a change of side costs beyond the walk (the pusher stops, turns)
STUCK_SCORE = 0.3       # best cost removed per step below which the controller is stuck...
RECOVERY_CLEARANCE = 30.0  # ... and, with the T this close to a wall, works it off the wall
RECOVERY_WEIGHT = 10.0  # cost per px of missing clearance while doing so
SHORTLIST = 12         # contacts rolled out per step (the impulse model picks them)
SWITCH_RATIO = 1.35     # another contact must score this many times better to take over
ARRIVED = 1.0           # px from its stand-off point at which a walk to a contact has ended

Pose = tuple  # (x, y, angle) of a block's body origin
CostFn = Callable[[Sequence[Pose]], float]


@dataclass(frozen=True)
class Contact:
    """A place to push the T from, in the T's body frame.

    ``point`` lies on the outline, ``normal`` is the inward normal there (the push direction),
    ``lever`` is ``(point - cog) x normal``. ``edge`` names the straight piece of outline it is
    on and ``span`` that piece's extent along it (the pusher can slide along an edge while it
    pushes: the contacts are frictionless).
    """

    name: str
    point: tuple
    normal: tuple
    edge: str
    span: tuple

    @property
    def lever(self) -> float:
        px, py = self.point[0] - TEE_COG[0], self.point[1] - TEE_COG[1]
        return px * self.normal[1] - py * self.normal[0]


def _contacts() -> tuple[Contact, ...]:
    out = []
    for x in (-52, -40, -28, -16, -6, 6, 16, 28, 40, 52):           # top of the bar
        out.append(Contact(f"top{x:+d}", (float(x), 0.0), (0.0, 1.0), "top", (-58.0, 58.0)))
    for x in (33, 45, 55):                                          # under the bar
        out.append(Contact(f"under{x:+d}", (float(x), 30.0), (0.0, -1.0), "under+",
                           (31.0, 58.0)))
        out.append(Contact(f"under{-x:+d}", (float(-x), 30.0), (0.0, -1.0), "under-",
                           (-58.0, -31.0)))
    out.append(Contact("end+60", (60.0, 15.0), (-1.0, 0.0), "end+", (2.0, 28.0)))
    out.append(Contact("end-60", (-60.0, 15.0), (1.0, 0.0), "end-", (2.0, 28.0)))
    for y in (48, 62, 76, 90, 104, 116):                            # sides of the stem
        out.append(Contact(f"side+{y}", (15.0, float(y)), (-1.0, 0.0), "side+", (46.0, 118.0)))
        out.append(Contact(f"side-{y}", (-15.0, float(y)), (1.0, 0.0), "side-", (46.0, 118.0)))
    for x in (-8, 0, 8):                                            # foot of the stem
        out.append(Contact(f"foot{x:+d}", (float(x), 120.0), (0.0, -1.0), "foot", (-12.0, 12.0)))
    return tuple(out)


CONTACTS = _contacts()
# the T as two rectangles (body frame): bar then stem, as (x0, y0, x1, y1)
_RECTS = ((-60.0, 0.0, 60.0, 30.0), (-15.0, 30.0, 15.0, 120.0))


def _to_world(pose: Pose, p) -> tuple[float, float]:
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    return (x + c * p[0] - s * p[1], y + s * p[0] + c * p[1])


def _rot(pose: Pose, v) -> tuple[float, float]:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def _to_body(pose: Pose, q) -> tuple[float, float]:
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    dx, dy = q[0] - x, q[1] - y
    return (c * dx + s * dy, -s * dx + c * dy)


def push_effect(pose: Pose, contact: Contact, delta: float) -> Pose:
    """The body-origin pose after pushing ``contact`` by ``delta`` px along its normal, by the
    frictionless impulse model of the module docstring (no walls, no other blocks)."""
    lever = contact.lever
    move = delta / (1.0 + lever * lever / TEE_INERTIA)
    turn = delta * lever / (TEE_INERTIA + lever * lever)
    nx, ny = _rot(pose, contact.normal)
    cx, cy = _to_world(pose, TEE_COG)
    cx, cy = cx + nx * move, cy + ny * move
    a = pose[2] + turn
    c, s = math.cos(a), math.sin(a)
    return (cx - (c * TEE_COG[0] - s * TEE_COG[1]), cy - (s * TEE_COG[0] + c * TEE_COG[1]), a)


def wall_clearance(pose: Pose) -> float:
    """Smallest distance from the T's outline to the boundary walls (negative: pressed in)."""
    best = math.inf
    for part in tee_polygons(*pose):
        for x, y in part:
            best = min(best, x - WALL_LO, WALL_HI - x, y - WALL_LO, WALL_HI - y)
    return best


# --- travel: shortest paths round the blocks ----------------------------------------------------
def _segment_hits_rect(a, b, rect, pose: Pose, margin: float) -> bool:
    """Whether segment ``a-b`` (world) passes within ``margin`` of ``rect`` (body frame of ``pose``)."""
    x0, y0, x1, y1 = rect[0] - margin, rect[1] - margin, rect[2] + margin, rect[3] + margin
    ax, ay = _to_body(pose, a)
    bx, by = _to_body(pose, b)
    t0, t1 = 0.0, 1.0
    for p, d, lo, hi in ((ax, bx - ax, x0, x1), (ay, by - ay, y0, y1)):
        if abs(d) < 1e-12:
            if p < lo or p > hi:
                return False
            continue
        u0, u1 = (lo - p) / d, (hi - p) / d
        if u0 > u1:
            u0, u1 = u1, u0
        t0, t1 = max(t0, u0), min(t1, u1)
        if t0 > t1:
            return False
    return True


def _inside_rect(q, rect, pose: Pose, margin: float) -> bool:
    x, y = _to_body(pose, q)
    return rect[0] - margin < x < rect[2] + margin and rect[1] - margin < y < rect[3] + margin


class TravelMap:
    """Visibility graph round the blocks of one scene: the detour corners and what sees what."""

    def __init__(self, poses: Sequence[Pose]):
        self.poses = list(poses)
        nodes = []
        for pose in self.poses:
            for r in _RECTS:
                m = NODE_CLEARANCE
                for bx, by in ((r[0] - m, r[1] - m), (r[2] + m, r[1] - m),
                               (r[2] + m, r[3] + m), (r[0] - m, r[3] + m)):
                    q = _to_world(pose, (bx, by))
                    # the pusher cannot leave the workspace: a corner beyond it moves in to the
                    # edge, and stays a node while the pusher still fits there
                    q = (min(max(q[0], 0.0), WORKSPACE), min(max(q[1], 0.0), WORKSPACE))
                    if not self._blocked_point(q, PATH_CLEARANCE):
                        nodes.append(q)
        self.nodes = nodes
        n = len(nodes)
        self.adj = [[] for _ in range(n)]
        for i in range(n):
            for j in range(i + 1, n):
                if self.visible(nodes[i], nodes[j]):
                    d = math.dist(nodes[i], nodes[j])
                    self.adj[i].append((j, d))
                    self.adj[j].append((i, d))

    def _blocked_point(self, q, margin: float) -> bool:
        return any(_inside_rect(q, r, p, margin) for p in self.poses for r in _RECTS)

    def visible(self, a, b, margin: float = PATH_CLEARANCE) -> bool:
        """Whether the pusher can go straight from ``a`` to ``b`` keeping ``margin`` off the T's."""
        return not any(_segment_hits_rect(a, b, r, p, margin) for p in self.poses for r in _RECTS)

    def way_out(self, start):
        """Where a pusher that is inside a block's outline (pressed in against a wall) should go
        first: straight out of the rectangle it is deepest in, to the travel clearance."""
        for pose in self.poses:
            for r in _RECTS:
                if _inside_rect(start, r, pose, 0.0):
                    x, y = _to_body(pose, start)
                    m = PATH_CLEARANCE + 1.0
                    outs = [((r[0] - m, y), x - r[0]), ((r[2] + m, y), r[2] - x),
                            ((x, r[1] - m), y - r[1]), ((x, r[3] + m), r[3] - y)]
                    q = min(outs, key=lambda o: o[1])[0]
                    q = _to_world(pose, q)
                    return (min(max(q[0], 0.0), WORKSPACE), min(max(q[1], 0.0), WORKSPACE))
        return None

    def distances(self, start) -> tuple[list[float], list[int], float]:
        """Dijkstra from ``start`` over the corners; ``(dist, previous, start_margin)``.

        A pusher already touching a block (just after a push) sees out with a smaller margin.
        """
        margin = PATH_CLEARANCE
        while margin > 0.0 and self._blocked_point(start, margin):
            margin -= 3.0
        margin = max(margin, 0.0)
        n = len(self.nodes)
        dist = [math.inf] * n
        prev = [-1] * n
        heap = []
        for i, q in enumerate(self.nodes):
            if self.visible(start, q, margin):
                dist[i] = math.dist(start, q)
                heapq.heappush(heap, (dist[i], i))
        while heap:
            d, i = heapq.heappop(heap)
            if d > dist[i]:
                continue
            for j, w in self.adj[i]:
                if d + w < dist[j]:
                    dist[j] = d + w
                    prev[j] = i
                    heapq.heappush(heap, (dist[j], j))
        return dist, prev, margin

    def route(self, start, goal, tree, goal_margin: float) -> tuple[float, list]:
        """Shortest route ``start -> goal`` (length, waypoints after ``start``) given ``tree``."""
        dist, prev, start_margin = tree
        if self.visible(start, goal, min(start_margin, goal_margin)):
            return math.dist(start, goal), [goal]
        best, via = math.inf, -1
        for i, q in enumerate(self.nodes):
            if dist[i] < math.inf and self.visible(q, goal, goal_margin):
                d = dist[i] + math.dist(q, goal)
                if d < best:
                    best, via = d, i
        if via < 0:
            return math.inf, []
        path = [goal]
        while via >= 0:
            path.append(self.nodes[via])
            via = prev[via]
        return best, path[::-1]


def carrot(start, path: Sequence, lead: float) -> tuple[float, float]:
    """The point ``lead`` px along the polyline ``start, *path`` (its end if shorter)."""
    px, py = start
    left = lead
    for qx, qy in path:
        d = math.hypot(qx - px, qy - py)
        if d >= left:
            t = left / d
            return (px + t * (qx - px), py + t * (qy - py))
        left -= d
        px, py = qx, qy
    return (px, py)


# --- the controller ----------------------------------------------------------------------------
@dataclass
class Decision:
    """What the controller chose at a step (kept for diagnostics and tests)."""

    contact: Contact
    pushing: bool
    target: tuple
    score: float


#: ``cost(sim, start_state) -> float``: the task's cost of the scene in ``sim`` (lower is better);
#: an optional ``cost.path(sim) -> float`` is added after every rollout step (what a push passes
#: through, not only where it ends).
SimCost = Callable[[Sim, np.ndarray], float]


def push_target(pose: Pose, contact: Contact, speed: float) -> tuple[float, float]:
    """Pusher target that pushes ``contact`` at about ``speed`` px/step.

    The pusher's PD law lags a steadily moving target by two steps of motion, so a target
    ``2 * speed`` beyond the contact position keeps it pushing at that speed; the lateral part
    holds the pusher on the contact's line as the block turns under it.
    """
    nx, ny = _rot(pose, contact.normal)
    px, py = _to_world(pose, contact.point)
    lead = 2.0 * speed - AGENT_RADIUS
    return (px + nx * lead, py + ny * lead)


def _with_wall_clearance(cost: SimCost, block: int) -> SimCost:
    """``cost`` plus :data:`RECOVERY_WEIGHT` per px that ``block`` is closer to a wall than
    :data:`RECOVERY_CLEARANCE` (the rescue cost of a T stuck at a wall)."""

    def rescue(sim: Sim, start: np.ndarray) -> float:
        gap = RECOVERY_CLEARANCE - wall_clearance(sim.block_pose(block))
        return cost(sim, start) + RECOVERY_WEIGHT * max(0.0, gap)

    if hasattr(cost, "path"):
        rescue.path = cost.path
    return rescue


class PushController:
    """Push one block of a scene so that a task cost falls: closed loop, one decision a step.

    Each step scores every contact of :data:`CONTACTS` by a short rollout of the push on a
    private copy of the physics (the env's own space is never touched, so recorded actions replay
    exactly), divides the cost it removes by the steps it takes (walking there included), and
    pushes from the best, keeping the current contact unless another scores
    :data:`SWITCH_RATIO` times better.

    Parameters
    ----------
    n_blocks : int
        Blocks in the scene.
    statics : sequence of StaticBox
        The task's extra walls, as the controller should know them.
    horizon : int
        Steps of a scoring rollout.
    push_speed : tuple of float
        ``(slowest, fastest)`` push speed (px/step); it falls with the cost left (below
        ``slow_below``), so that the last pushes onto a goal are small.
    """

    def __init__(self, n_blocks: int = 1, statics: Sequence[StaticBox] = (), horizon: int = 6,
                 push_speed: tuple = (2.5, 14.0), slow_below: float = 40.0):
        self.sim = Sim(n_blocks, statics)
        self.horizon = int(horizon)
        self.push_speed = push_speed
        self.slow_below = float(slow_below)
        self.reset()

    def reset(self) -> None:
        """Forget the current contact (a new episode, or a new block to push)."""
        self.current: Contact | None = None
        self.last: Decision | None = None

    def set_statics(self, statics: Sequence[StaticBox]) -> None:
        """Change the walls the controller knows about (e.g. a stop found by trying)."""
        self.sim = Sim(self.sim.n_blocks, statics)

    # --- rollouts ------------------------------------------------------------------------------
    def _load(self, state: np.ndarray, agent=None) -> None:
        """The scene of ``state`` in the private sim, the pusher at rest at ``agent`` if given."""
        self.sim.load_physical_state(state)
        if agent is not None:
            self.sim.agent.position = agent
            self.sim.agent.velocity = (0.0, 0.0)

    def evaluate(self, state: np.ndarray, block: int, contact: Contact, cost: SimCost,
                 speed: float, start=None, horizon: int | None = None) -> tuple[float, int]:
        """``(lowest cost, steps to it)`` of pushing ``contact`` for :attr:`horizon` steps.

        The pusher starts from ``start`` at rest (the stand-off point behind the contact) or,
        if None, where it is in ``state``.
        """
        self._load(state, start)
        sim = self.sim
        path = getattr(cost, "path", None)
        best, best_k, extra = cost(sim, state), 0, 0.0
        for k in range(1, (horizon or self.horizon) + 1):
            sim.step(push_target(sim.block_pose(block), contact, speed))
            if path is not None:
                extra += path(sim)
            c = cost(sim, state) + extra
            if c < best - 1e-9:
                best, best_k = c, k
        return best, best_k

    def _in_corridor(self, agent, pose: Pose, contact: Contact, slack: float = 0.0) -> bool:
        """Whether the pusher is lined up behind ``contact``'s edge (or already pushing it), so
        that it can get to the contact by sliding along the edge."""
        bx, by = _to_body(pose, agent)
        nx, ny = contact.normal
        dx, dy = bx - contact.point[0], by - contact.point[1]
        along = -(dx * nx + dy * ny)          # distance behind the contact, along -n
        # position along the edge (the edge runs along x for normals +-y, along y for +-x)
        pos = bx if nx == 0.0 else by
        lo, hi = contact.span
        return AGENT_RADIUS - 12.0 <= along <= AGENT_RADIUS + APPROACH_GAP + 8.0 + slack \
            and lo - 2.0 - slack <= pos <= hi + 2.0 + slack

    def _speed(self, cost_now: float) -> float:
        lo, hi = self.push_speed
        return lo + (hi - lo) * min(1.0, cost_now / self.slow_below)

    def _score(self, state, block, cost, now, speed, travel, tree, horizon) -> list:
        """``(score, contact, path, push_now)`` of every contact whose push lowers the cost.

        A contact is scored as a walk to its stand-off point and a push from there; if the
        pusher is lined up behind it already, also as a push from where it is, and the better
        of the two counts (a push that stalls from here sends the pusher back to line up anew).
        Only the contacts the pusher can get to are considered, and of those only the
        :data:`SHORTLIST` best by the impulse model are rolled out.
        """
        agent = (float(state[0]), float(state[1]))
        pose = tuple(state[4 + 6 * block: 7 + 6 * block])
        pushing_before = self.last is not None and self.last.pushing
        reachable = {}
        for c in CONTACTS:
            nxw, nyw = _rot(pose, c.normal)
            pw = _to_world(pose, c.point)
            stand = (pw[0] - nxw * (AGENT_RADIUS + APPROACH_GAP),
                     pw[1] - nyw * (AGENT_RADIUS + APPROACH_GAP))
            if not (0.0 <= stand[0] <= WORKSPACE and 0.0 <= stand[1] <= WORKSPACE):
                continue  # no room behind it: the T is against a wall there
            if travel._blocked_point(stand, AGENT_RADIUS):
                continue  # the pusher would not fit there (another part of a block is in the way)
            slack = 6.0 if (pushing_before and c == self.current) else 0.0
            here = self._in_corridor(agent, pose, c, slack)
            length, path = travel.route(agent, stand, tree, AGENT_RADIUS + 1.0)
            if here or math.isfinite(length):
                reachable[c] = (stand, here, length, path)
        scored = []
        for c in self._shortlist(state, block, cost, now, speed, list(reachable)):
            stand, here, length, path = reachable[c]
            options = []
            if here:
                best, k = self.evaluate(state, block, c, cost, speed, horizon=horizon)
                options.append((now - best, k, 0.0, [], True))
            if math.isfinite(length):
                best, k = self.evaluate(state, block, c, cost, speed, start=stand,
                                        horizon=horizon)
                options.append((now - best, k + SWITCH_STEPS, length, path, False))
            for gain, k, length, path, push_now in options:
                if gain > 1e-6:
                    score = gain / (k + length / TRAVEL_SPEED + 1.0)
                    scored.append((score, c, path, push_now))
        return scored

    def _shortlist(self, state, block, cost, now, speed, contacts: list[Contact]
                   ) -> list[Contact]:
        """Of ``contacts``, the :data:`SHORTLIST` best by the impulse model's estimate of a short
        push, plus every one on the current contact's edge (kept in :data:`CONTACTS` order, so
        that the rollouts run in the same order every time)."""
        pose = tuple(state[4 + 6 * block: 7 + 6 * block])
        sim = self.sim
        body = sim.blocks[block]
        est = []
        for c in contacts:
            x, y, a = push_effect(pose, c, 3.0 * speed)
            body.angle = a
            body.position = (x, y)
            est.append((now - cost(sim, state), c))
        self._load(state)
        keep = {c for _, c in sorted(est, key=lambda e: -e[0])[:SHORTLIST]}
        if self.current is not None:
            keep |= {c for c in contacts if c.edge == self.current.edge}
        return [c for c in CONTACTS if c in keep]

    @staticmethod
    def _bounded(agent, target) -> np.ndarray:
        """``target`` moved to within :data:`MAX_LEAD` of the pusher and into the workspace."""
        dx, dy = target[0] - agent[0], target[1] - agent[1]
        d = math.hypot(dx, dy)
        if d > MAX_LEAD:
            dx, dy = dx * MAX_LEAD / d, dy * MAX_LEAD / d
        return np.array((min(max(agent[0] + dx, 0.0), WORKSPACE),
                         min(max(agent[1] + dy, 0.0), WORKSPACE)), dtype=np.float32)

    def act(self, state: np.ndarray, block: int, cost: SimCost) -> np.ndarray:
        """The pusher target for this step.

        Parameters
        ----------
        state : numpy.ndarray
            The env's physical state (``Sim.physical_state`` layout).
        block : int
            Index of the block to push.
        cost : callable
            The task's cost (see :data:`SimCost`).
        """
        state = np.asarray(state, dtype=np.float64)
        agent = (float(state[0]), float(state[1]))
        poses = [tuple(state[4 + 6 * i: 7 + 6 * i]) for i in range(self.sim.n_blocks)]
        pose = poses[block]
        travel = TravelMap(poses)
        out = travel.way_out(agent)
        if out is not None:
            # pressed into a block (it is against a wall): back out before anything else
            self.current = None
            self.last = None
            return self._bounded(agent, out)
        # a fresh space for this step's rollouts, so that what they find is a function of the
        # scene and not of contact caches that earlier steps' rollouts left (rebuilding for
        # every rollout would be cleaner still, and cost a third of the controller's time)
        self.sim.rebuild()
        self._load(state)
        now = cost(self.sim, state)
        speed = self._speed(now)
        tree = travel.distances(agent)
        scored = self._score(state, block, cost, now, speed, travel, tree, self.horizon)
        if max((r[0] for r in scored), default=0.0) < STUCK_SCORE \
                and wall_clearance(pose) < RECOVERY_CLEARANCE:
            # next to a wall and no push pays: the T is stuck there (no room for the pusher on
            # its wall side). Work it off the wall first, looking further ahead: the pushes
            # that do so turn it about its contact with the wall.
            rescue = _with_wall_clearance(cost, block)
            self._load(state)
            now = rescue(self.sim, state)
            scored = self._score(state, block, rescue, now, speed, travel, tree,
                                 3 * self.horizon)
        elif not scored:
            # no push pays within the horizon: look further ahead
            scored = self._score(state, block, cost, now, speed, travel, tree, 3 * self.horizon)
        if not scored:
            # nothing helps from here: hold still (the scene or the sub-goal must change)
            self.current = None
            self.last = None
            return np.array(agent, dtype=np.float32)
        best = max(scored, key=lambda r: r[0])
        mine = [r for r in scored if r[1] == self.current]
        if mine and best[1] != self.current:
            cur = max(mine, key=lambda r: r[0])
            if best[0] < SWITCH_RATIO * cur[0]:
                best = cur
        score, contact, path, pushing = best
        self.current = contact
        if not pushing and math.dist(agent, path[-1]) < ARRIVED:
            # the walk is over (the pusher stands behind the contact): push. Walking on would
            # send the pusher where it is, and the same scene would decide the same again.
            pushing = True
        if pushing:
            target = push_target(pose, contact, speed)
        else:
            target = carrot(agent, path, 2.0 * TRAVEL_SPEED)
        target = self._bounded(agent, target)
        self.last = Decision(contact, pushing, tuple(float(v) for v in target), score)
        return target
