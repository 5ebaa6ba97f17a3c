"""Small helpers the task files share: sampling T poses by centre of gravity, region tests."""

from __future__ import annotations

import math

import numpy as np

from pusht_tasks.core import TEE_COG, TEE_RADIUS, AGENT_RADIUS


def origin_from_cog(cx: float, cy: float, angle: float) -> tuple[float, float, float]:
    """Body-origin pose ``(x, y, angle)`` of a T whose centre of gravity is at ``(cx, cy)``."""
    c, s = math.cos(angle), math.sin(angle)
    return (cx - (c * TEE_COG[0] - s * TEE_COG[1]), cy - (s * TEE_COG[0] + c * TEE_COG[1]), angle)


def sample_agent(rng: np.random.Generator, cogs, low=(40.0, 40.0), high=(472.0, 472.0),
                 clearance: float = 10.0) -> np.ndarray:
    """Draw a pusher position in the box ``[low, high]`` that touches none of the T's (discs at
    their centres of gravity of radius ``TEE_RADIUS``). Rejection sampling from ``rng``."""
    for _ in range(1000):
        p = rng.uniform(low, high)
        if all(math.hypot(p[0] - cx, p[1] - cy) > TEE_RADIUS + AGENT_RADIUS + clearance
               for cx, cy in cogs):
            return p
    raise RuntimeError("could not place the pusher away from the blocks; widen the sampling box")
