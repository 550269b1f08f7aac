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
from dataclasses import dataclass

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


def side_wall(walls: Walls, side: str, window: float = 1.2) -> int | None:
    """The nearest *usable* segment whose closest point lies within ``window`` of +-90 degrees,
    nearness counting ALONG_WEIGHT metres per radian that the wall's travel direction is turned
    from the car's heading (a door jamb across the car's way is not the wall it follows).

    Perception's own choice (Walls.left/right) may be a poor fit across a corner or an open door;
    a controller that plans around corners needs the real walls on either side of them.
    """
    centre = math.pi / 2 if side == "left" else -math.pi / 2
    best: tuple[float, int] | None = None
    for i, seg in enumerate(walls.segments):
        if not usable(seg):
            continue
        c = closest_point(seg)
        if abs(math.remainder(math.atan2(c[1], c[0]) - centre, 2 * math.pi)) > window:
            continue
        u = travel(seg, side)
        d = norm(c) + ALONG_WEIGHT * abs(math.atan2(u[1], u[0]))
        if best is None or d < best[0]:
            best = (d, i)
    return None if best is None else best[1]


@dataclass
class Concave:
    """The followed wall meets a wall ahead that turns away from the followed side."""

    front: int
    """Index of the front wall in Walls.segments."""
    corner: Vec
    """Where the two wall lines meet (laser frame)."""
    turn: float
    """Signed turning angle from the followed wall's travel direction to the front wall's (rad)."""


def concave_corner(walls: Walls, followed: int, side: str, tolerance: float = 0.6, end_tolerance: float = 1.0) -> Concave | None:
    """The nearest wall ahead that meets the followed wall in a concave corner.

    A candidate turns away from the followed side by 20..170 degrees, and the lines' meeting point
    lies ahead of the car, within ``end_tolerance`` of the followed wall's *forward* end (perception
    often stops a wall short of an acute corner) and within ``tolerance`` of the candidate segment (so a far wall that only its infinite line would reach is not a corner, nor
    is the jamb of a door the car has just passed, which meets the wall at its rear end).
    """
    s = walls.segments[followed]
    n_s, u_s = normal(s), travel(s, side)
    end_s = forward_end(s, side)
    best: Concave | None = None
    away = -1.0 if side == "left" else 1.0
    for i, t in enumerate(walls.segments):
        if i == followed or not usable(t):
            continue
        turn = angle_between(u_s, travel(t, side))
        if not (math.radians(20) < turn * away < math.radians(170)):
            continue
        c = intersect(n_s, s.r, normal(t), t.r)
        if c is None or dot(c, u_s) <= 0.0:
            continue
        if distance(c, end_s) > end_tolerance or point_segment_distance(c, t) > tolerance:
            continue
        far = max(endpoints(t), key=lambda q: distance(q, c))
        if dot(far, n_s) > s.r - 0.1:
            continue  # it runs from the wall line away from the car: a door jamb, not a wall ahead
        if best is None or dot(c, u_s) < dot(best.corner, u_s):
            best = Concave(front=i, corner=c, turn=turn)
    return best


def continuation(walls: Walls, followed: int, side: str, max_gap: float, tolerance: float = 0.5) -> int | None:
    """A segment that resumes the followed wall's line after a gap of 0.1 m .. ``max_gap``: a
    doorway. Judged by segment *endpoints* near the line, of any fit quality: beside an open door
    perception often fits the wall beyond it together with the door's jamb, and a poor fit still
    says where the wall resumes. A wall turning away at the end (a corner) starts at the end
    itself (gap ~ 0), so it is no continuation."""
    s = walls.segments[followed]
    n_s, u_s = normal(s), travel(s, side)
    end = forward_end(s, side)
    away = -1.0 if side == "left" else 1.0
    for i, t in enumerate(walls.segments):
        if i == followed or t.length() < 0.1:
            continue
        ends = endpoints(t)
        inward = min(dot(q, n_s) for q in ends) < s.r - 0.1
        if angle_between(u_s, travel(t, side)) * away > math.radians(20) and inward:
            continue  # a wall ahead reaching in toward the car is a corner's front wall, not a door
        for q in ends:
            gap = dot(sub(q, end), u_s)
            if abs(dot(q, n_s) - s.r) <= tolerance and 0.1 < gap <= max_gap:
                return i
    return None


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
