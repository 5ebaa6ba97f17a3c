"""Task costs the experts' push controller lowers (``cost(sim, start_state) -> float``).

A cost sees the scene in a simulator (the controller's private copy, mid-rollout) and the state
the rollout started from. Lower is better; a cost may carry ``cost.path(sim) -> float``, which
the controller adds after every rollout step (a penalty on what a push passes through).
"""

from __future__ import annotations

import math
from typing import Sequence

from pusht_tasks.core import Sim, tee_cog, tee_polygons
from pusht_tasks.experts.controller import WALL_HI, WALL_LO

#: The T's outline closer than this to the boundary walls costs, more the closer it gets: a T
#: against a wall cannot be pushed away from it (there is no room for the pusher behind it), so
#: pushes that end there must pay for it.
WALL_MARGIN = 20.0
WALL_COST = 100.0   # ... rising linearly to this at the wall


def wall_penalty(sim: Sim, block: int, margin: float = WALL_MARGIN,
                 side_margin: float | None = None) -> float:
    """Rises linearly from 0 with ``block``'s outline ``margin`` px from a wall to
    :data:`WALL_COST` touching it (and on, pressed into it). ``side_margin``, if given, is the
    margin of the left and right walls instead."""
    side = margin if side_margin is None else side_margin
    worst = 0.0
    for part in tee_polygons(*sim.block_pose(block)):
        for x, y in part:
            worst = max(worst, (WALL_LO + side - x) / side, (x - (WALL_HI - side)) / side,
                        (WALL_LO + margin - y) / margin, (y - (WALL_HI - margin)) / margin)
    return WALL_COST * worst


def cog_distance_cost(block: int, target: Sequence[float], others_weight: float = 3.0,
                      side_wall_margin: float | None = None):
    """Cost: distance of ``block``'s centre of gravity to ``target``, the displacement of the
    other blocks (``others_weight`` per px) and :func:`wall_penalty` (``side_wall_margin``: its
    margin at the left and right walls)."""
    tx, ty = float(target[0]), float(target[1])

    def cost(sim: Sim, start) -> float:
        cx, cy = sim.block_cog(block)
        c = math.hypot(cx - tx, cy - ty) + wall_penalty(sim, block, side_margin=side_wall_margin)
        for j in range(sim.n_blocks):
            if j != block:
                x0, y0, a0 = start[4 + 6 * j: 7 + 6 * j]
                sx, sy = tee_cog(x0, y0, a0)
                ex, ey = sim.block_cog(j)
                c += others_weight * math.hypot(ex - sx, ey - sy)
        return c

    return cost
