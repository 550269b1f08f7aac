"""Synthetic laser scans of known walls for the perception tests (exact ray/segment intersection; no tests here)."""

from __future__ import annotations

import math

import numpy as np

from schemas.messages import LaserScan


def cast(walls: list[tuple[float, float, float, float]], angles: np.ndarray, range_max: float) -> np.ndarray:
    """Range along each laser-frame angle to the nearest of ``walls`` (x0, y0, x1, y1); inf if none."""
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    w = np.asarray(walls, dtype=np.float64)
    ax, ay, ex, ey = w[:, 0], w[:, 1], w[:, 2] - w[:, 0], w[:, 3] - w[:, 1]
    den = dx * ey - dy * ex  # ray x (wall direction)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # parallel or huge walls: no hit, masked below
        t = (ax * ey - ay * ex) / den  # distance along the ray
        u = (ax * dy - ay * dx) / den  # position along the wall, 0..1
    hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    r = np.where(hit, t, np.inf).min(axis=1)
    r[r > range_max] = np.inf
    return r


def scan(walls, beams: int = 1081, fov: float = math.radians(270.0), noise: float = 0.0, dropout: float = 0.0,
         seed: int = 0, range_min: float = 0.06, range_max: float = 10.0) -> LaserScan:
    rng = np.random.default_rng(seed)
    inc = fov / (beams - 1)
    angles = -fov / 2 + np.arange(beams) * inc
    r = cast(walls, angles, range_max)
    finite = np.isfinite(r)
    r[finite] += rng.normal(0.0, noise, int(finite.sum())) if noise > 0 else 0.0
    if dropout > 0:
        r[rng.random(beams) < dropout] = np.nan
    return LaserScan(stamp=1.0, angle_min=-fov / 2, angle_max=-fov / 2 + (beams - 1) * inc, angle_increment=inc,
                     range_min=range_min, range_max=range_max, ranges=r.astype(np.float32))


STRAIGHT = [(-6.0, 1.0, 8.0, 1.0)]
"""A long wall 1 m to the left, parallel to the car."""
CORRIDOR = [(-6.0, 1.0, 8.0, 1.0), (-6.0, -1.5, 8.0, -1.5)]
"""Walls 1 m left and 1.5 m right."""
CORNER_RIGHT = [(-6.0, 1.0, 3.0, 1.0), (3.0, 1.0, 3.0, -6.0)]
"""Left wall meets a front wall 3 m ahead at a right angle, corner (3, 1); open to the right."""


def corner_at(angle_deg: float, x: float = 3.0, y: float = 1.0, length: float = 7.0):
    """Left wall y = 1 up to (x, y), then a front wall leaving it at interior angle ``angle_deg``."""
    a = math.radians(angle_deg)
    # Interior angle between the left wall going back (-x) and the front wall going down-right.
    d = (-math.cos(a), -math.sin(a))
    return [(-6.0, y, x, y), (x, y, x + length * d[0], y + length * d[1])]


DOORWAY = [(-6.0, 1.0, 1.0, 1.0), (2.0, 1.0, 8.0, 1.0), (1.0, 1.0, 1.0, 3.0), (2.0, 1.0, 2.0, 3.0), (1.0, 3.0, 2.0, 3.0)]
"""Left wall with a 1 m doorway from x = 1 to 2 into a small room 2 m deep."""
CONVEX = [(-6.0, 1.0, 2.0, 1.0), (2.0, 1.0, 2.0, 6.0)]
"""Left wall ends at x = 2 where the building turns away to the left (convex corner)."""
