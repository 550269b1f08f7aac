"""Wall lines as the controllers see them: offsets toward the car, travel directions, corners.

All in the laser frame (x forward, y left). A WallSegment's Hesse normal n = (cos theta, sin theta)
points from the car to the wall (r >= 0), so the wall offset by d toward the car is n.x = r - d.
The *travel direction* of a wall is the direction along it that keeps the wall on the followed
side; it is defined for any wall, a front wall included, which is what lets one rule handle side
walls, walls ahead and walls seen at any angle.

Points and directions are plain ``(x, y)`` float tuples: a scan has a handful of walls, and at that
size Python float arithmetic is several times cheaper than numpy's per-call overhead (this runs
once per scan on the latency path, scan -> drive).
"""

from __future__ import annotations

import math

from schemas.messages import Walls, WallSegment

Vec = tuple[float, float]

MIN_WALL_M = 0.25
"""Shorter segments are clutter, not walls to follow or turn on."""
ALONG_WEIGHT = 0.5
"""m/rad: how much a wall turned across the car counts as farther away (side_wall)."""
MAX_RESIDUAL_M = 0.06
"""A fit this poor (RMS) is two walls fitted as one (a corner seen obliquely), not a wall."""


# --- 2-D vectors as tuples ---------------------------------------------------------------------

def add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1])


def sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1])


def scale(k: float, a: Vec) -> Vec:
    return (k * a[0], k * a[1])


def along(p: Vec, k: float, u: Vec) -> Vec:
    """p + k u."""
    return (p[0] + k * u[0], p[1] + k * u[1])


def dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1]


def cross(a: Vec, b: Vec) -> float:
    return a[0] * b[1] - a[1] * b[0]


def norm(a: Vec) -> float:
    return math.hypot(a[0], a[1])


def distance(a: Vec, b: Vec) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def angle_between(u: Vec, v: Vec) -> float:
    """Signed angle turning direction u into direction v (rad, counter-clockwise positive)."""
    return math.atan2(cross(u, v), dot(u, v))


# --- walls -------------------------------------------------------------------------------------

def usable(seg: WallSegment) -> bool:
    return seg.length() >= MIN_WALL_M and seg.residual <= MAX_RESIDUAL_M


def normal(seg: WallSegment) -> Vec:
    return (math.cos(seg.theta), math.sin(seg.theta))


def travel(seg: WallSegment, side: str) -> Vec:
    """Unit direction along the wall with the wall on ``side`` of the car."""
    c, s = math.cos(seg.theta), math.sin(seg.theta)
    return (s, -c) if side == "left" else (-s, c)


def intersect(n1: Vec, c1: float, n2: Vec, c2: float) -> Vec | None:
    """Point with n1.x = c1 and n2.x = c2, None for (nearly) parallel lines."""
    det = n1[0] * n2[1] - n1[1] * n2[0]
    if abs(det) < 1e-6:
        return None
    return ((c1 * n2[1] - c2 * n1[1]) / det, (n1[0] * c2 - n2[0] * c1) / det)


def endpoints(seg: WallSegment) -> tuple[Vec, Vec]:
    return (seg.x0, seg.y0), (seg.x1, seg.y1)


def _nearest_on(a: Vec, b: Vec, p: Vec) -> Vec:
    """The point of segment a-b nearest p."""
    ab = sub(b, a)
    l2 = dot(ab, ab)
    t = 0.0 if l2 == 0 else min(1.0, max(0.0, dot(sub(p, a), ab) / l2))
    return along(a, t, ab)


def point_segment_distance(p: Vec, seg: WallSegment) -> float:
    a, b = endpoints(seg)
    return distance(_nearest_on(a, b, p), p)


def forward_end(seg: WallSegment, side: str) -> Vec:
    """The endpoint that lies farther along the travel direction."""
    a, b = endpoints(seg)
    u = travel(seg, side)
    return b if dot(b, u) >= dot(a, u) else a


def rear_end(seg: WallSegment, side: str) -> Vec:
    a, b = endpoints(seg)
    u = travel(seg, side)
    return a if dot(b, u) >= dot(a, u) else b


def closest_point(seg: WallSegment) -> Vec:
    """The point of the segment nearest the laser."""
    a, b = endpoints(seg)
    return _nearest_on(a, b, (0.0, 0.0))


def fillet(p: Vec, u_in: Vec, u_out: Vec, radius: float, step: float = 0.05) -> list[Vec]:
    """Points of the arc of ``radius`` tangent to the line into ``p`` along u_in and out along u_out."""
    turn = angle_between(u_in, u_out)
    if abs(turn) < 1e-3:
        return [p]
    tangent = radius * math.tan(abs(turn) / 2.0)
    start = along(p, -tangent, u_in)
    centre = along(start, math.copysign(radius, turn), (-u_in[1], u_in[0]))
    a0 = math.atan2(start[1] - centre[1], start[0] - centre[0])
    n = max(2, int(abs(turn) * radius / step) + 1)
    step_angle = turn / (n - 1)
    angles = [a0 + k * step_angle for k in range(n - 1)] + [a0 + turn]
    return [(centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a)) for a in angles]
