"""Shared dynamics core of Memory-T-Bench: the Push-T physics, T-block geometry and coverage.

Every task of the benchmark steps the same :class:`Sim`, which rebuilds the reference Push-T
scene (gym-pusht / Diffusion Policy) operation for operation: the same walls, the same kinematic
pusher driven by the same PD law, the same T-block (including the reference's quirks: the moment
of inertia is twice the bar's, the shapes keep pymunk's default friction of 0 because the
reference sets ``friction`` on the bodies, where pymunk ignores it), ``space.damping = 0`` (a
body's velocity is wiped at every substep, so blocks move only while pushed) and 10 physics
substeps of 10 ms per control step.

Why pymunk is pinned to 6.11.1 (``setup.cfg``): the reference runs on pymunk < 7, and bit-exact
agreement with it needs the same Chipmunk build. The same code on pymunk 7.x diverges from the
reference in about half of 60-step contact-rich cases, some after 7 steps; on 6.11.1 it matches
exactly (``tests/test_pusht_reference.py`` checks this against a committed fixture).

Coordinates are the reference's: pixels of a 512 x 512 workspace, x to the right, y downwards in
images (pymunk's y axis drawn without flipping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pymunk

# --- reference constants (gym-pusht PushTEnv) ---------------------------------------------------
WORKSPACE = 512.0
AGENT_RADIUS = 15.0
AGENT_START = (256.0, 400.0)
BLOCK_START = (256.0, 300.0)
K_P = 100.0
K_V = 20.0
DT = 0.01
N_SUBSTEPS = 10  # control at 10 Hz, physics at 100 Hz
CONTROL_HZ = 10
WALL_RADIUS = 2.0
WALLS = (((5.0, 506.0), (5.0, 5.0)), ((5.0, 5.0), (506.0, 5.0)),
         ((506.0, 5.0), (506.0, 506.0)), ((5.0, 506.0), (506.0, 506.0)))
TEE_SCALE = 30.0
TEE_LENGTH = 4.0
TEE_MASS = 1.0
SUCCESS_COVERAGE = 0.95

# The T in its body frame, in the reference's vertex order (pymunk builds the hull from it).
_S, _L = TEE_SCALE, TEE_LENGTH
TEE_BAR = ((-_L * _S / 2, _S), (_L * _S / 2, _S), (_L * _S / 2, 0.0), (-_L * _S / 2, 0.0))
TEE_STEM = ((-_S / 2, _S), (-_S / 2, _L * _S), (_S / 2, _L * _S), (_S / 2, _S))
# Counter-clockwise (positive shoelace area) copies for clipping and rasterizing.
TEE_BAR_CCW = ((-60.0, 0.0), (60.0, 0.0), (60.0, 30.0), (-60.0, 30.0))
TEE_STEM_CCW = ((-15.0, 30.0), (15.0, 30.0), (15.0, 120.0), (-15.0, 120.0))
TEE_AREA = 120.0 * 30.0 + 30.0 * 90.0
TEE_COG = (0.0, 45.0)  # mean of the two boxes' centroids, as in the reference
# Distance from the centre of gravity to the farthest vertex: a disc of this radius holds the T.
TEE_RADIUS = max(math.hypot(x - TEE_COG[0], y - TEE_COG[1]) for x, y in TEE_BAR_CCW + TEE_STEM_CCW)

PUSHT_GOAL_POSE = (256.0, 256.0, math.pi / 4)


# --- geometry -----------------------------------------------------------------------------------
def tee_polygons(x: float, y: float, angle: float) -> tuple[list, list]:
    """World vertices (CCW) of the T's bar and stem for a body at origin ``(x, y)`` and ``angle``.

    Parameters
    ----------
    x, y : float
        Position of the body's origin (the reference's ``block.position``).
    angle : float
        Body angle in radians.

    Returns
    -------
    tuple of list
        ``(bar, stem)``, each a list of four ``(x, y)`` tuples.
    """
    c, s = math.cos(angle), math.sin(angle)
    bar = [(x + c * px - s * py, y + s * px + c * py) for px, py in TEE_BAR_CCW]
    stem = [(x + c * px - s * py, y + s * px + c * py) for px, py in TEE_STEM_CCW]
    return bar, stem


def tee_cog(x: float, y: float, angle: float) -> tuple[float, float]:
    """World position of the T's centre of gravity for a body at origin ``(x, y)`` and ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    return (x + c * TEE_COG[0] - s * TEE_COG[1], y + s * TEE_COG[0] + c * TEE_COG[1])


def clip_convex(subject: Sequence, clip: Sequence) -> list:
    """Intersect two convex CCW polygons (Sutherland-Hodgman).

    Pure Python on purpose: for these 4-gons it is ~5x faster than building shapely geometries,
    and coverage is evaluated at every control step.

    Parameters
    ----------
    subject, clip : sequence of (x, y)
        Convex polygons with counter-clockwise (positive-area) vertex order.

    Returns
    -------
    list of (x, y)
        The intersection polygon (empty when they do not overlap).
    """
    out = list(subject)
    for i in range(len(clip)):
        if not out:
            break
        ax, ay = clip[i - 1]
        bx, by = clip[i]
        ex, ey = bx - ax, by - ay
        inp, out = out, []
        px, py = inp[-1]
        p_in = ex * (py - ay) - ey * (px - ax) >= 0.0
        for qx, qy in inp:
            q_in = ex * (qy - ay) - ey * (qx - ax) >= 0.0
            if q_in != p_in:
                dx, dy = qx - px, qy - py
                t = (ey * (px - ax) - ex * (py - ay)) / (ex * dy - ey * dx)
                out.append((px + t * dx, py + t * dy))
            if q_in:
                out.append((qx, qy))
            px, py, p_in = qx, qy, q_in
    return out


def polygon_area(poly: Sequence) -> float:
    """Signed shoelace area of a polygon (positive for CCW order)."""
    s = 0.0
    for i in range(len(poly)):
        x0, y0 = poly[i - 1]
        x1, y1 = poly[i]
        s += x0 * y1 - x1 * y0
    return 0.5 * s


def tee_coverage(block_pose: Sequence[float], goal_pose: Sequence[float]) -> float:
    """Fraction of the goal T's area covered by the block T (the reference's success measure).

    The bar and stem of each T have disjoint interiors, so the intersection area is the sum of
    the four convex pairwise intersections; this equals the reference's shapely computation to
    rounding (checked in the tests).

    Parameters
    ----------
    block_pose, goal_pose : sequence of float
        ``(x, y, angle)`` of the body origin.

    Returns
    -------
    float
        Coverage in [0, 1].
    """
    bx, by = tee_cog(*block_pose)
    gx, gy = tee_cog(*goal_pose)
    if (bx - gx) ** 2 + (by - gy) ** 2 > (2.0 * TEE_RADIUS) ** 2:
        return 0.0
    blocks = tee_polygons(*block_pose)
    goals = tee_polygons(*goal_pose)
    inter = 0.0
    for b in blocks:
        for g in goals:
            p = clip_convex(b, g)
            if len(p) >= 3:
                inter += polygon_area(p)
    return inter / TEE_AREA


# --- simulation ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class StaticBox:
    """An extra static wall (a convex polygon) that stops blocks; drawn unless ``visible=False``.

    The pusher is kinematic, as in the reference, and kinematic bodies never collide with static
    shapes, so walls stop blocks only (the reference's pusher also passes over its boundary walls).
    """

    vertices: tuple
    visible: bool = True


class Sim:
    """The Push-T physics: walls, a kinematic pusher and ``n_blocks`` T-blocks, plus extra statics.

    The construction order (walls, pusher, blocks, extras) is the reference's, so that with one
    block and no extras the pymunk space is the reference's, shape for shape.

    Parameters
    ----------
    n_blocks : int
        Number of T-blocks.
    statics : sequence of StaticBox
        Extra static polygons (task walls, invisible stops), added after the blocks.
    """

    def __init__(self, n_blocks: int = 1, statics: Sequence[StaticBox] = ()):
        self.n_blocks = int(n_blocks)
        self.statics = tuple(statics)
        self.rebuild()

    def rebuild(self) -> None:
        """Make a fresh pymunk space (no contact history) in the reference's start configuration."""
        space = pymunk.Space()
        space.gravity = 0, 0
        space.damping = 0.0
        space.add(*[pymunk.Segment(space.static_body, a, b, WALL_RADIUS) for a, b in WALLS])
        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        agent.position = AGENT_START
        space.add(agent, pymunk.Circle(agent, AGENT_RADIUS))
        blocks = []
        for _ in range(self.n_blocks):
            # The reference adds the bar's moment twice (its stem moment reuses the bar's
            # vertices); kept so that the rotational dynamics match.
            inertia = (pymunk.moment_for_poly(TEE_MASS, vertices=TEE_BAR)
                       + pymunk.moment_for_poly(TEE_MASS, vertices=TEE_BAR))
            body = pymunk.Body(TEE_MASS, inertia)
            bar, stem = pymunk.Poly(body, TEE_BAR), pymunk.Poly(body, TEE_STEM)
            body.center_of_gravity = (bar.center_of_gravity + stem.center_of_gravity) / 2
            body.angle = 0.0
            body.position = BLOCK_START
            space.add(body, bar, stem)
            blocks.append(body)
        for box in self.statics:
            space.add(pymunk.Poly(space.static_body, box.vertices))
        self.space, self.agent, self.blocks = space, agent, blocks

    def step(self, action: Sequence[float]) -> None:
        """Advance one control step (10 physics substeps) towards the pusher target ``action``.

        The arithmetic is the reference's, in the same order and in float64, so that the same
        action gives the same bits: ``v += (k_p (a - p) + k_v (0 - v)) dt`` then ``space.step``.
        """
        ax, ay = float(action[0]), float(action[1])
        agent, space = self.agent, self.space
        for _ in range(N_SUBSTEPS):
            px, py = agent.position
            vx, vy = agent.velocity
            agent.velocity = (vx + (K_P * (ax - px) + K_V * (0.0 - vx)) * DT,
                              vy + (K_P * (ay - py) + K_V * (0.0 - vy)) * DT)
            space.step(DT)

    def settle(self) -> None:
        """One bare physics substep, as the reference runs after placing bodies (resolves overlap)."""
        self.space.step(DT)

    # state access ---------------------------------------------------------------------------
    def agent_pos(self) -> np.ndarray:
        """Pusher position as a float64 array ``(2,)``."""
        return np.array(self.agent.position, dtype=np.float64)

    def block_pose(self, i: int = 0) -> tuple[float, float, float]:
        """``(x, y, angle)`` of block ``i``'s origin (angle unwrapped, as pymunk keeps it)."""
        b = self.blocks[i]
        x, y = b.position
        return (x, y, b.angle)

    def block_cog(self, i: int = 0) -> tuple[float, float]:
        """World centre of gravity of block ``i``."""
        return tee_cog(*self.block_pose(i))

    def physical_state(self) -> np.ndarray:
        """``[agent x, y, vx, vy] + per block [x, y, angle, vx, vy, omega]`` as float64."""
        a = self.agent
        out = [*a.position, *a.velocity]
        for b in self.blocks:
            out += [*b.position, b.angle, *b.velocity, b.angular_velocity]
        return np.array(out, dtype=np.float64)

    @property
    def physical_state_size(self) -> int:
        """Length of :meth:`physical_state`."""
        return 4 + 6 * self.n_blocks

    def set_physical_state(self, state: Sequence[float]) -> None:
        """Rebuild the space and set every body from a :meth:`physical_state` vector.

        Angles are set before positions so that the origin lands exactly where the vector says.
        Chipmunk's contact cache (warm-start impulses) is not part of the vector, so the steps that
        follow are deterministic but may differ by rounding from the original run's.
        """
        self.rebuild()
        self.load_physical_state(state)

    def load_physical_state(self, state: Sequence[float]) -> None:
        """Set every body from a :meth:`physical_state` vector in the current space (no rebuild:
        contact caches of earlier steps stay; the expert's rollouts use it between rebuilds)."""
        s = np.asarray(state, dtype=np.float64)
        self.agent.position = (s[0], s[1])
        self.agent.velocity = (s[2], s[3])
        for i, b in enumerate(self.blocks):
            x, y, ang, vx, vy, w = s[4 + 6 * i: 10 + 6 * i]
            b.angle = ang
            b.position = (x, y)
            b.velocity = (vx, vy)
            b.angular_velocity = w

    def place(self, agent_xy: Sequence[float], block_poses: Sequence[Sequence[float]],
              legacy_order: bool = False) -> None:
        """Rebuild, place the pusher and the blocks at rest, then run one settling substep.

        Parameters
        ----------
        agent_xy : sequence of float
            Pusher position.
        block_poses : sequence of (x, y, angle)
            Body-origin poses, one per block.
        legacy_order : bool
            Set each block's position before its angle, as the reference's ``reset_to_state``
            does (pymunk then rotates about the centre of gravity, so the origin moves; the
            reference keeps this for compatibility with its recorded data). Otherwise the angle
            is set first and the origin lands exactly on ``(x, y)``.
        """
        self.rebuild()
        self.agent.position = (float(agent_xy[0]), float(agent_xy[1]))
        for b, pose in zip(self.blocks, block_poses):
            if legacy_order:
                b.position = (float(pose[0]), float(pose[1]))
                b.angle = float(pose[2])
            else:
                b.angle = float(pose[2])
                b.position = (float(pose[0]), float(pose[1]))
        self.settle()
