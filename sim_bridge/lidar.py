"""Simulated 2D LiDAR: sensor profiles and a ray caster over the map's distance field.

The caster is sphere tracing: every beam advances by the free distance around its current point
(minus half a cell diagonal, so it cannot jump over a wall), at least ``MIN_STEP`` cells, until it
enters a blocked cell or passes the maximum range. The error is below one cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_bridge.occupancy_map import OccupancyMap

MIN_STEP = 0.3
"""Smallest advance in cells: bounds the range error and the work for grazing beams."""
_HALF_DIAGONAL = 0.7072


@dataclass(frozen=True)
class LidarProfile:
    name: str
    beams: int
    fov: float
    """Field of view (rad), centred on the x axis."""
    rate_hz: float
    range_min: float
    range_max: float
    noise_std: float = 0.0
    dropout: float = 0.0
    """Probability that a beam returns nothing (+inf)."""

    @property
    def angle_min(self) -> float:
        return -self.fov / 2.0

    @property
    def angle_increment(self) -> float:
        return self.fov / (self.beams - 1)

    def angles(self) -> np.ndarray:
        return self.angle_min + np.arange(self.beams, dtype=np.float64) * self.angle_increment


PROFILES = {
    "ust10lx": LidarProfile("ust10lx", beams=1081, fov=math.radians(270.0), rate_hz=40.0, range_min=0.06, range_max=10.0),
    "mit_sim": LidarProfile("mit_sim", beams=100, fov=4.71, rate_hz=50.0, range_min=0.0, range_max=10.0, noise_std=0.01),
}


def cast_rays(grid: OccupancyMap, x: float, y: float, angles: np.ndarray, max_range: float) -> np.ndarray:
    """Ranges (m) from map-frame point (x, y) along map-frame headings ``angles``; inf beyond max_range."""
    gx, gy = grid.world_to_grid(x, y)
    theta = np.asarray(angles, dtype=np.float64) - grid.origin[2]
    dx, dy = np.cos(theta), np.sin(theta)
    rows, cols = grid.blocked.shape
    dist = grid.distance
    limit = max_range / grid.resolution
    t = np.zeros(theta.shape)
    result = np.full(theta.shape, np.inf)
    active = np.arange(theta.size)
    ox, oy = float(gx), float(gy)
    while active.size:
        px = ox + t[active] * dx[active]
        py = oy + t[active] * dy[active]
        col = np.floor(px).astype(np.int64)
        row = np.floor(py).astype(np.int64)
        inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
        d = np.zeros(active.size, dtype=np.float32)
        d[inside] = dist[row[inside], col[inside]]
        hit = d <= 0.0
        result[active[hit]] = t[active[hit]]
        step = np.maximum(d - _HALF_DIAGONAL, MIN_STEP)
        t[active] += step
        keep = ~hit & (t[active] <= limit)
        active = active[keep]
    result *= grid.resolution
    result[result > max_range] = np.inf
    return result
