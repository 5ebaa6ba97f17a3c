"""Sampling-based push planner over the env's own simulator (the experts' motor skill).

A *push primitive* is: retreat from the block, travel around it on a circle that clears it, drop
in behind it at the chosen side, then push through it for a few steps at a chosen speed. The
planner samples primitives, rolls each out on a private copy of the physics (a second
:class:`~pusht_tasks.core.Sim` built with the same layout and set to the env's current bodies)
and returns the action sequence of the cheapest. The env's own pymunk space is never touched,
so recorded actions replay exactly without the expert.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from pusht_tasks.core import AGENT_RADIUS, TEE_RADIUS, Sim, StaticBox, tee_cog, tee_polygons

CLEAR_RADIUS = TEE_RADIUS + AGENT_RADIUS + 12.0  # a pusher this far from the CoG cannot touch
ARC_STEP = 0.55       # radians of travel around the block per control step
CostFn = Callable[[Sim, np.ndarray], float]


@dataclass(frozen=True)
class Push:
    """The push of the chosen primitive, for closed-loop execution: along ``direction`` from
    ``start`` (the drop-in point) at ``speed`` px/step, planned ``steps`` long."""

    start: tuple
    direction: tuple
    speed: float
    steps: int

    def target(self, k: int) -> tuple:
        """Pusher target of push step ``k`` (1-based), clipped to the workspace."""
        x = self.start[0] + self.direction[0] * self.speed * k
        y = self.start[1] + self.direction[1] * self.speed * k
        return (min(max(x, 0.0), 512.0), min(max(y, 0.0), 512.0))


class PushPlanner:
    """Plan pushes of one block on a private simulator.

    Parameters
    ----------
    n_blocks : int
        Blocks in the scene.
    statics : sequence of StaticBox
        Extra static walls the planner should know about.
    candidate_seed : int
        Seed of the candidate set. Every :meth:`plan` call draws its candidates afresh from this
        seed, so the same situation (state and goal) always gets the same push: a consistent
        demonstrator, whose actions a policy can learn as a function of what it sees. (Candidates
        drawn from one running generator gave near-identical states of two Multi-Goals
        demonstrations pushes a median 24.5 px apart, against 6.9 px with a fixed set;
        ``scripts/demo_consistency.py``.)
    """

    def __init__(self, n_blocks: int, statics: Sequence[StaticBox], candidate_seed: int = 0):
        self.sim = Sim(n_blocks, statics)
        self.candidate_seed = int(candidate_seed)
        self.last_push: Push | None = None  # the best candidate of the last plan() call

    # --- rollouts ------------------------------------------------------------------------------
    def _load(self, state: np.ndarray) -> None:
        # set the bodies in place (no rebuild: the stale contact cache does not matter here)
        sim = self.sim
        sim.agent.position = (state[0], state[1])
        sim.agent.velocity = (state[2], state[3])
        for i, b in enumerate(sim.blocks):
            x, y, ang, vx, vy, w = state[4 + 6 * i: 10 + 6 * i]
            b.angle = ang
            b.position = (x, y)
            b.velocity = (vx, vy)
            b.angular_velocity = w

    def rollout(self, state: np.ndarray, actions: Sequence, cost: CostFn) -> float:
        """Cost after executing ``actions`` from the physical ``state``.

        If ``cost`` has a ``path`` attribute (``path(sim) -> float``), it is added after every
        step: a penalty on what the block passes through, not only on where it ends.
        """
        self._load(state)
        path = getattr(cost, "path", None)
        extra = 0.0
        for a in actions:
            self.sim.step(a)
            if path is not None:
                extra += path(self.sim)
        return cost(self.sim, state) + extra

    # --- primitives ----------------------------------------------------------------------------
    @staticmethod
    def primitive(state: np.ndarray, block: int, phi: float, offset: float, speed: float,
                  n_push: int) -> list:
        """Actions of one push primitive on ``block`` from side ``phi``.

        Parameters
        ----------
        state : numpy.ndarray
            Physical state (``Sim.physical_state`` layout).
        block : int
            Index of the block to push.
        phi : float
            Direction (radians) from the block's CoG to where the pusher drops in; the push goes
            the opposite way, towards the CoG.
        offset : float
            Lateral offset of the push line from the CoG (px), to turn the block.
        speed : float
            Pusher target advance per step while pushing (px).
        n_push : int
            Push steps.
        """
        ax, ay = state[0], state[1]
        x, y, ang = state[4 + 6 * block: 7 + 6 * block]
        cx, cy = tee_cog(x, y, ang)
        ux, uy = -math.cos(phi), -math.sin(phi)          # push direction
        px, py = -uy, ux                                  # lateral unit vector
        acts = []
        r = math.hypot(ax - cx, ay - cy)
        th = math.atan2(ay - cy, ax - cx)
        dth = (phi - th + math.pi) % (2 * math.pi) - math.pi
        if abs(dth) > 0.35 or r > CLEAR_RADIUS + 40.0:
            # go round: first out to the clearing circle, then along it
            if r < CLEAR_RADIUS:
                acts.append((cx + CLEAR_RADIUS * math.cos(th), cy + CLEAR_RADIUS * math.sin(th)))
            n_arc = int(math.ceil(abs(dth) / ARC_STEP))
            for k in range(1, n_arc + 1):
                t = th + dth * k / n_arc
                acts.append((cx + (CLEAR_RADIUS + 8.0) * math.cos(t),
                             cy + (CLEAR_RADIUS + 8.0) * math.sin(t)))
        # drop in just outside the block's extent along the push line
        verts = [v for part in tee_polygons(x, y, ang) for v in part]
        support = max((cx - vx) * ux + (cy - vy) * uy for vx, vy in verts)
        d0 = support + AGENT_RADIUS + 2.0
        qx, qy = cx - ux * d0 + px * offset, cy - uy * d0 + py * offset
        acts.append((qx, qy))
        acts.append((qx, qy))
        for k in range(1, n_push + 1):
            acts.append((qx + ux * speed * k, qy + uy * speed * k))
        return [(min(max(a, 0.0), 512.0), min(max(b, 0.0), 512.0)) for a, b in acts]

    def plan(self, state: np.ndarray, block: int, goal_dir: float, cost: CostFn,
             n_samples: int = 32, speeds: Sequence[float] = (6.0, 12.0, 20.0),
             pushes: Sequence[int] = (3, 6, 10), spread: float = 1.1,
             offsets: Sequence[float] = (-25.0, -10.0, 0.0, 10.0, 25.0),
             time_cost: float = 0.3, rng: np.random.Generator | None = None
             ) -> tuple[list, float]:
        """Sample primitives around ``goal_dir`` and return the best ``(actions, cost)``.

        ``goal_dir`` is the direction the block should move; candidates drop in on the opposite
        side, spread by up to ``spread`` radians, plus a few from any side. ``time_cost`` per
        step favours short primitives among equally good ones. Candidates come from the fixed
        set (``candidate_seed``) unless ``rng`` is given: a fresh draw, to get out of a situation
        where the fixed set's best push made no progress.
        """
        base = goal_dir + math.pi
        rng = rng if rng is not None else np.random.default_rng(self.candidate_seed)
        best, best_cost, best_push = None, math.inf, None
        for k in range(n_samples):
            if k < n_samples * 3 // 4:
                phi = base + rng.uniform(-spread, spread) * (0.0 if k == 0 else 1.0)
            else:
                phi = rng.uniform(-math.pi, math.pi)
            off = 0.0 if k == 0 else float(rng.choice(offsets))
            sp = float(rng.choice(speeds))
            n = int(rng.choice(pushes))
            acts = self.primitive(state, block, phi, off, sp, n)
            c = self.rollout(state, acts, cost) + time_cost * len(acts)
            if c < best_cost:
                best, best_cost = acts, c
                best_push = Push(start=acts[len(acts) - n - 1],
                                 direction=(-math.cos(phi), -math.sin(phi)), speed=sp, steps=n)
        self.last_push = best_push
        return best, best_cost

    def push_continues(self, state: np.ndarray, push: "Push", done: int, cost: CostFn,
                       lookahead: int = 3, min_gain: float = 0.5) -> tuple | None:
        """The next push target if pushing on along ``push`` still pays, else None.

        After ``done`` push steps, rolls out the next ``lookahead`` ones from the *current*
        state; the push goes on while they lower the cost by at least ``min_gain``. This makes
        the end of a push a function of what is there to see (block, pusher, their motion)
        rather than of a step count drawn when the push was planned, which a policy looking
        at the scene could not know.
        """
        ahead = [push.target(done + j) for j in range(1, lookahead + 1)]
        if self.rollout(state, ahead, cost) < self.rollout(state, [], cost) - min_gain:
            return ahead[0]
        return None


WALL_MARGIN = 5.0  # a T closer than this to the boundary walls is hard to push back out


def wall_penalty(sim: Sim, block: int) -> float:
    """100 if ``block`` ends within ``WALL_MARGIN`` of the boundary walls (the pusher cannot get
    behind a T pressed flat against a wall: its targets stop at the workspace edge)."""
    lo, hi = 7.0 + WALL_MARGIN, 504.0 - WALL_MARGIN
    for part in tee_polygons(*sim.block_pose(block)):
        for x, y in part:
            if x < lo or x > hi or y < lo or y > hi:
                return 100.0
    return 0.0


def cog_distance_cost(block: int, target: Sequence[float], others_weight: float = 3.0) -> CostFn:
    """Cost: distance of ``block``'s CoG to ``target``, displacement of the other blocks, and
    :func:`wall_penalty`."""
    tx, ty = float(target[0]), float(target[1])

    def cost(sim: Sim, start: np.ndarray) -> float:
        cx, cy = sim.block_cog(block)
        c = math.hypot(cx - tx, cy - ty) + wall_penalty(sim, block)
        for j in range(sim.n_blocks):
            if j != block:
                x0, y0, a0 = start[4 + 6 * j: 7 + 6 * j]
                sx, sy = tee_cog(x0, y0, a0)
                ex, ey = sim.block_cog(j)
                c += others_weight * math.hypot(ex - sx, ey - sy)
        return c

    return cost
