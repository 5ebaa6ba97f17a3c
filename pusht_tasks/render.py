"""Fast numpy rasterizer for Memory-T-Bench frames (no pygame, no OpenCV at run time).

The scene is drawn at ``supersample`` times the output resolution and box-filtered down, which
gives anti-aliased edges. Static parts (walls, goal regions, track dividers) are drawn once into a
cached background; each frame copies it and draws only the moving parts, each restricted to its
bounding box, so a 96 x 96 frame costs a few hundred microseconds.

The palette and the drawing conventions follow the reference Push-T renderer: white floor, light
green goal, a light-slate-grey T drawn as a lighter fill with a darker 2 px outline around each of
its two boxes, and a royal-blue pusher with a lighter core (radius 15, core radius 11).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from pusht_tasks.core import AGENT_RADIUS, WALL_RADIUS, WALLS, WORKSPACE, tee_polygons

WHITE = (255, 255, 255)
LIGHT_GREEN = (144, 238, 144)
LIGHT_GRAY = (211, 211, 211)
ROYAL_BLUE = (65, 105, 225)
SLATE_GRAY = (119, 136, 153)
TOMATO = (255, 99, 71)
DARK_ORCHID = (153, 50, 204)
LEMON_CHIFFON = (255, 236, 139)
TRACK_FLOOR = (235, 235, 235)
WALL_GRAY = (140, 140, 140)


def light_color(color: Sequence[int]) -> tuple[int, int, int]:
    """The reference's fill shade: each channel times 1.2, capped at 255."""
    return tuple(int(min(1.2 * c, 255.0)) for c in color)


@dataclass
class StaticLayer:
    """One static drawing item: ``kind`` is ``"poly"`` (convex CCW vertices), ``"disc"``
    ((cx, cy, r)), ``"ring"`` ((cx, cy, r, width)) or ``"segment"`` ((a, b, radius))."""

    kind: str
    geom: tuple
    color: tuple


@dataclass
class Scene:
    """What a task draws: the static layers, then the T-blocks (outline colours), then the pusher."""

    statics: list = field(default_factory=list)
    block_colors: tuple = (SLATE_GRAY,)


def pusht_walls() -> list:
    """The four boundary walls of the reference scene as static layers."""
    return [StaticLayer("segment", (a, b, WALL_RADIUS), LIGHT_GRAY) for a, b in WALLS]


class Renderer:
    """Rasterize a :class:`Scene` at ``size`` x ``size`` pixels.

    Parameters
    ----------
    scene : Scene
        Static layers and block colours.
    size : int
        Output width and height in pixels.
    supersample : int
        Samples per pixel along each axis (anti-aliasing).
    """

    def __init__(self, scene: Scene, size: int = 96, supersample: int = 2):
        self.size = int(size)
        self.ss = int(supersample)
        self.n = self.size * self.ss
        self.scale = self.n / WORKSPACE  # samples per workspace unit
        self.block_colors = [(np.array(light_color(c), np.uint8), np.array(c, np.uint8))
                             for c in scene.block_colors]
        self.agent_outer = np.array(ROYAL_BLUE, np.uint8)
        self.agent_inner = np.array(light_color(ROYAL_BLUE), np.uint8)
        bg = np.empty((self.n, self.n, 3), np.uint8)
        bg[:] = WHITE
        for layer in scene.statics:
            self._draw_static(bg, layer)
        self.background = bg
        self.background_small = self._downsample(bg)

    def _downsample(self, img: np.ndarray) -> np.ndarray:
        k = self.ss
        if k == 1:
            return img.copy()
        acc = np.zeros((self.size, self.size, 3), np.uint16)
        for i in range(k):
            for j in range(k):
                acc += img[i::k, j::k]
        return ((acc + (k * k) // 2) // (k * k)).astype(np.uint8)

    # primitives -----------------------------------------------------------------------------
    def _bbox(self, xmin, ymin, xmax, ymax):
        s, n = self.scale, self.n
        c0 = max(int(np.floor(xmin * s)), 0)
        r0 = max(int(np.floor(ymin * s)), 0)
        c1 = min(int(np.ceil(xmax * s)) + 1, n)
        r1 = min(int(np.ceil(ymax * s)) + 1, n)
        return r0, r1, c0, c1

    def _grid(self, r0, r1, c0, c1):
        # sample centres, in workspace units
        inv = 1.0 / self.scale
        xs = ((np.arange(c0, c1) + 0.5) * inv)[None, :]
        ys = ((np.arange(r0, r1) + 0.5) * inv)[:, None]
        return xs, ys

    def _fill_poly(self, img, verts, color, grow=0.0):
        v = np.asarray(verts, np.float64)
        r0, r1, c0, c1 = self._bbox(v[:, 0].min() - grow, v[:, 1].min() - grow,
                                    v[:, 0].max() + grow, v[:, 1].max() + grow)
        if r1 <= r0 or c1 <= c0:
            return
        xs, ys = self._grid(r0, r1, c0, c1)
        mask = None
        for i in range(len(v)):
            ax, ay = v[i - 1]
            ex, ey = v[i][0] - ax, v[i][1] - ay
            # signed distance to the edge line, positive inside a CCW polygon
            d = (ex * (ys - ay) - ey * (xs - ax)) >= -grow * np.hypot(ex, ey)
            mask = d if mask is None else mask & d
        img[r0:r1, c0:c1][mask] = color

    def _fill_disc(self, img, cx, cy, r, color):
        r0, r1, c0, c1 = self._bbox(cx - r, cy - r, cx + r, cy + r)
        if r1 <= r0 or c1 <= c0:
            return
        xs, ys = self._grid(r0, r1, c0, c1)
        mask = (xs - cx) ** 2 + (ys - cy) ** 2 <= r * r
        img[r0:r1, c0:c1][mask] = color

    def _fill_segment(self, img, a, b, radius, color):
        (ax, ay), (bx, by) = a, b
        r0, r1, c0, c1 = self._bbox(min(ax, bx) - radius, min(ay, by) - radius,
                                    max(ax, bx) + radius, max(ay, by) + radius)
        xs, ys = self._grid(r0, r1, c0, c1)
        ex, ey = bx - ax, by - ay
        t = np.clip(((xs - ax) * ex + (ys - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        mask = (xs - ax - t * ex) ** 2 + (ys - ay - t * ey) ** 2 <= radius * radius
        img[r0:r1, c0:c1][mask] = color

    def _draw_static(self, img, layer: StaticLayer):
        col = np.array(layer.color, np.uint8)
        if layer.kind == "poly":
            self._fill_poly(img, layer.geom, col)
        elif layer.kind == "disc":
            self._fill_disc(img, *layer.geom, col)
        elif layer.kind == "ring":
            cx, cy, r, w = layer.geom
            inner = img.copy()
            self._fill_disc(img, cx, cy, r, col)
            # restore the inside from the copy taken before the outer disc
            r0, r1, c0, c1 = self._bbox(cx - r, cy - r, cx + r, cy + r)
            xs, ys = self._grid(r0, r1, c0, c1)
            m = (xs - cx) ** 2 + (ys - cy) ** 2 <= (r - w) ** 2
            img[r0:r1, c0:c1][m] = inner[r0:r1, c0:c1][m]
        elif layer.kind == "segment":
            self._fill_segment(img, *layer.geom, col)
        else:
            raise ValueError(f"unknown static layer kind {layer.kind!r}; use poly, disc, ring "
                             "or segment")

    # frame ------------------------------------------------------------------------------------
    def render(self, agent_xy: Sequence[float], block_poses: Sequence[Sequence[float]]) -> np.ndarray:
        """Draw one frame.

        Parameters
        ----------
        agent_xy : sequence of float
            Pusher position.
        block_poses : sequence of (x, y, angle)
            Body-origin poses of the T-blocks, in the scene's block order.

        Returns
        -------
        numpy.ndarray
            ``(size, size, 3)`` uint8 RGB image (row = y, column = x).
        """
        k = self.ss
        img = self.background.copy()
        # only the union of the moving parts' boxes needs supersampling and filtering
        ax, ay = float(agent_xy[0]), float(agent_xy[1])
        parts = [part for pose in block_poses for part in tee_polygons(*pose)]
        xs = [x for part in parts for x, _ in part] + [ax - AGENT_RADIUS, ax + AGENT_RADIUS]
        ys = [y for part in parts for _, y in part] + [ay - AGENT_RADIUS, ay + AGENT_RADIUS]
        r0, r1, c0, c1 = self._bbox(min(xs) - 3.0, min(ys) - 3.0, max(xs) + 3.0, max(ys) + 3.0)
        for pose, (fill, outline) in zip(block_poses, self.block_colors):
            for part in tee_polygons(*pose):
                # outline: the polygon grown by the reference's 2 px line radius ...
                self._fill_poly(img, part, outline, grow=2.0)
                # ... then the lighter fill inside the polygon shrunk by it
                self._fill_poly(img, part, fill, grow=-2.0)
        self._fill_disc(img, ax, ay, AGENT_RADIUS, self.agent_outer)
        self._fill_disc(img, ax, ay, AGENT_RADIUS - 4.0, self.agent_inner)
        if k == 1:
            return img
        out = self.background_small.copy()
        r0, c0 = r0 // k, c0 // k
        r1, c1 = min(-(-r1 // k), self.size), min(-(-c1 // k), self.size)
        if r1 > r0 and c1 > c0:
            region = img[r0 * k:r1 * k, c0 * k:c1 * k].astype(np.uint16)
            acc = np.zeros((r1 - r0, c1 - c0, 3), np.uint16)
            for i in range(k):
                for j in range(k):
                    acc += region[i::k, j::k]
            out[r0:r1, c0:c1] = (acc + (k * k) // 2) // (k * k)
        return out
