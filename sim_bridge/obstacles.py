"""Obstacles in the map frame: their geometry at a given time, for the LiDAR and for collisions.

Why analytic: a 2 cm chair leg is thinner than a 5 cm map cell, so rasterising it would either
erase it or fatten it to a cell; instead the LiDAR intersects every beam with circles (posts, the
moving foot) and segments (box edges) exactly, and the footprint test is exact too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from schemas.scenario import Box, Moving, Obstacle, Post


@dataclass
class _MovingState:
    spec: Moving
    triggered_at: float | None = None


@dataclass
class ObstacleField:
    obstacles: list[Obstacle] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._moving = [_MovingState(o) for o in self.obstacles if isinstance(o, Moving)]
        self._static_circles = np.array([[o.x, o.y, o.radius] for o in self.obstacles if isinstance(o, Post)], dtype=np.float64).reshape(-1, 3)
        segs = []
        for o in self.obstacles:
            if isinstance(o, Box):
                c = o.corners()
                segs += [(*c[i], *c[(i + 1) % 4]) for i in range(4)]
        self.segments = np.array(segs, dtype=np.float64).reshape(-1, 4)
        self.circles = self._static_circles
        self.update(0.0, 0.0)

    def moving_now(self) -> list[tuple[float, float, float]]:
        """(x, y, radius) of every moving obstacle at the last ``update``."""
        k = len(self._static_circles)
        return [(float(x), float(y), float(r)) for x, y, r in self.circles[k:]]

    def __bool__(self) -> bool:
        return bool(self.obstacles)

    def update(self, time: float, travelled: float) -> None:
        """Trigger moving obstacles whose time or distance has come and place them at ``time``."""
        moving = []
        for m in self._moving:
            s = m.spec
            if m.triggered_at is None and (
                (s.at_time is not None and time >= s.at_time) or (s.at_distance is not None and travelled >= s.at_distance)
            ):
                m.triggered_at = time
            moving.append([*self._position(m, time), s.radius])
        if moving:
            self.circles = np.vstack([self._static_circles, np.array(moving, dtype=np.float64)])

    @staticmethod
    def _position(m: _MovingState, time: float) -> tuple[float, float]:
        (x0, y0), (x1, y1) = m.spec.start, m.spec.end
        if m.triggered_at is None:
            return x0, y0
        length = math.hypot(x1 - x0, y1 - y0)
        if length == 0.0:
            return x0, y0
        walk = length / m.spec.speed
        t = time - m.triggered_at
        if m.spec.hold is not None and t > walk + m.spec.hold:
            f = max(0.0, 1.0 - (t - walk - m.spec.hold) / walk)  # walking back
        else:
            f = min(1.0, t / walk)
        return x0 + f * (x1 - x0), y0 + f * (y1 - y0)

    def names(self) -> list[str]:
        """Names in the order of ``hit``'s indices: posts, moving, boxes."""
        posts = [o for o in self.obstacles if isinstance(o, Post)]
        moving = [m.spec for m in self._moving]
        boxes = [o for o in self.obstacles if isinstance(o, Box)]
        return [o.name or f"{o.kind}{i}" for i, o in enumerate(posts + moving + boxes)]

    def hit(self, corners: np.ndarray) -> str:
        """Name of an obstacle that overlaps the convex footprint ``corners`` (4, 2), or ''."""
        names = self.names()
        for i, (cx, cy, r) in enumerate(self.circles):
            if _circle_hits_rect(cx, cy, r, corners):
                return names[i]
        boxes = [o for o in self.obstacles if isinstance(o, Box)]
        for j, b in enumerate(boxes):
            if _convex_overlap(np.array(b.corners()), corners):
                return names[len(self.circles) + j]
        return ""


def _circle_hits_rect(cx: float, cy: float, r: float, corners: np.ndarray) -> bool:
    """Exact: distance from the centre to the rectangle (corners in order) is below r."""
    o = corners[0]
    ex, ey = corners[1] - o, corners[3] - o
    lx, ly = np.hypot(*ex), np.hypot(*ey)
    px, py = cx - o[0], cy - o[1]
    a = min(max((px * ex[0] + py * ex[1]) / lx, 0.0), lx)
    b = min(max((px * ey[0] + py * ey[1]) / ly, 0.0), ly)
    qx = o[0] + ex[0] / lx * a + ey[0] / ly * b
    qy = o[1] + ex[1] / lx * a + ey[1] / ly * b
    return math.hypot(cx - qx, cy - qy) < r


def _convex_overlap(p: np.ndarray, q: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons (vertices in order)."""
    for poly in (p, q):
        edges = np.roll(poly, -1, axis=0) - poly
        for ex, ey in edges:
            n = np.array([-ey, ex])
            a, b = p @ n, q @ n
            if a.max() < b.min() or b.max() < a.min():
                return False
    return True
