"""Shared geometry of wall extraction: scan to points, line fits, and the Walls summary."""

from __future__ import annotations

import math

import numpy as np

from schemas.messages import FollowedWall, LaserScan, Walls, WallSegment
from schemas.params import PerceptionParams

MIN_WALL_LENGTH_M = 0.25
"""Shorter segments are kept in Walls.segments but never chosen as the followed wall."""


def scan_points(scan: LaserScan, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Valid returns as laser-frame points (N, 2) in beam order, and their beam indices.

    Invalid: NaN, +-inf, zero, below range_min, above range_max or ``max_range`` (REP 117).
    """
    r = scan.ranges.astype(np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r > 0.0) & (r >= scan.range_min) & (r <= min(scan.range_max, max_range))
    index = np.flatnonzero(ok)
    angles = scan.angle_min + index * scan.angle_increment
    rv = r[index]
    return np.column_stack((rv * np.cos(angles), rv * np.sin(angles))), index


def fit_segment(points: np.ndarray) -> WallSegment:
    """Total-least-squares line through ``points`` (ordered), clipped to the first and last point."""
    centroid = points.mean(axis=0)
    centred = points - centroid
    cov = centred.T @ centred
    # Normal = eigenvector of the smallest eigenvalue of the 2x2 scatter matrix (closed form).
    a, b, c = cov[0, 0], cov[0, 1], cov[1, 1]
    phi = 0.5 * math.atan2(2.0 * b, a - c)  # direction of largest spread
    direction = np.array([math.cos(phi), math.sin(phi)])
    normal = np.array([-direction[1], direction[0]])
    r = float(normal @ centroid)
    if r < 0:
        normal, r = -normal, -r
    offsets = centred @ normal
    residual = float(math.sqrt(np.mean(offsets**2)))
    along_first = float((points[0] - centroid) @ direction)
    along_last = float((points[-1] - centroid) @ direction)
    p0 = centroid + along_first * direction
    p1 = centroid + along_last * direction
    return WallSegment(
        x0=float(p0[0]), y0=float(p0[1]), x1=float(p1[0]), y1=float(p1[1]), r=r,
        theta=math.atan2(normal[1], normal[0]), n_points=int(len(points)), residual=residual,
    )


def fold_direction(angle: float) -> float:
    """A line's direction folded into (-pi/2, pi/2]."""
    a = (angle + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a == -math.pi / 2 else a


def _closest_point(seg: WallSegment) -> tuple[float, float]:
    """Point of the segment closest to the laser origin."""
    dx, dy = seg.x1 - seg.x0, seg.y1 - seg.y0
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else min(1.0, max(0.0, -(seg.x0 * dx + seg.y0 * dy) / length2))
    return seg.x0 + t * dx, seg.y0 + t * dy


def followed_wall(segments: list[WallSegment], side: str, window: float) -> FollowedWall | None:
    """The nearest long segment whose closest point lies within ``window`` of +-90 deg."""
    centre = math.pi / 2 if side == "left" else -math.pi / 2
    best: tuple[float, int] | None = None
    for i, seg in enumerate(segments):
        if seg.length() < MIN_WALL_LENGTH_M:
            continue
        cx, cy = _closest_point(seg)
        bearing = math.atan2(cy, cx)
        if abs(math.remainder(bearing - centre, 2 * math.pi)) > window:
            continue
        d = math.hypot(cx, cy)
        if best is None or d < best[0]:
            best = (d, i)
    if best is None:
        return None
    seg = segments[best[1]]
    direction = math.atan2(seg.y1 - seg.y0, seg.x1 - seg.x0)
    return FollowedWall(side=side, distance=seg.r, angle=fold_direction(direction), segment=best[1])


def front_distance(points: np.ndarray, width: float) -> float:
    """Nearest point straight ahead within the car's width (m), inf when the way is open."""
    if points.size == 0:
        return math.inf
    ahead = (points[:, 0] > 0.0) & (np.abs(points[:, 1]) <= width / 2.0)
    return float(points[ahead, 0].min()) if ahead.any() else math.inf


def describe(scan: LaserScan, method: str, segments: list[WallSegment], points: np.ndarray, params: PerceptionParams) -> Walls:
    """Wrap a method's segments into Walls: both followed-wall candidates and the front distance."""
    return Walls(
        stamp=scan.stamp, seq=scan.seq, frame_id=scan.frame_id, method=method, segments=segments,
        left=followed_wall(segments, "left", params.side_window),
        right=followed_wall(segments, "right", params.side_window),
        front_distance=front_distance(points, params.front_width),
    )
