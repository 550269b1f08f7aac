"""Wall lines as the controllers see them: offsets toward the car, travel directions, corners.

All in the laser frame (x forward, y left). A WallSegment's Hesse normal n = (cos theta, sin theta)
points from the car to the wall (r >= 0), so the wall offset by d toward the car is n.x = r - d.
The *travel direction* of a wall is the direction along it that keeps the wall on the followed
side; it is defined for any wall, a front wall included, which is what lets one rule handle side
walls, walls ahead and walls seen at any angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from schemas.messages import Walls, WallSegment

MIN_WALL_M = 0.25
"""Shorter segments are clutter, not walls to follow or turn on."""
ALONG_WEIGHT = 0.5
"""m/rad: how much a wall turned across the car counts as farther away (side_wall)."""
MAX_RESIDUAL_M = 0.06
"""A fit this poor (RMS) is two walls fitted as one (a corner seen obliquely), not a wall."""


def usable(seg: WallSegment) -> bool:
    return seg.length() >= MIN_WALL_M and seg.residual <= MAX_RESIDUAL_M


def normal(seg: WallSegment) -> np.ndarray:
    return np.array([math.cos(seg.theta), math.sin(seg.theta)])


def travel(seg: WallSegment, side: str) -> np.ndarray:
    """Unit direction along the wall with the wall on ``side`` of the car."""
    n = normal(seg)
    return np.array([n[1], -n[0]]) if side == "left" else np.array([-n[1], n[0]])


def cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def intersect(n1: np.ndarray, c1: float, n2: np.ndarray, c2: float) -> np.ndarray | None:
    """Point with n1.x = c1 and n2.x = c2, None for (nearly) parallel lines."""
    det = n1[0] * n2[1] - n1[1] * n2[0]
    if abs(det) < 1e-6:
        return None
    return np.array([(c1 * n2[1] - c2 * n1[1]) / det, (n1[0] * c2 - n2[0] * c1) / det])


def endpoints(seg: WallSegment) -> tuple[np.ndarray, np.ndarray]:
    return np.array([seg.x0, seg.y0]), np.array([seg.x1, seg.y1])


def point_segment_distance(p: np.ndarray, seg: WallSegment) -> float:
    a, b = endpoints(seg)
    ab = b - a
    l2 = float(ab @ ab)
    t = 0.0 if l2 == 0 else min(1.0, max(0.0, float((p - a) @ ab) / l2))
    return float(np.hypot(*(a + t * ab - p)))


def forward_end(seg: WallSegment, side: str) -> np.ndarray:
    """The endpoint that lies farther along the travel direction."""
    a, b = endpoints(seg)
    u = travel(seg, side)
    return b if b @ u >= a @ u else a


def rear_end(seg: WallSegment, side: str) -> np.ndarray:
    a, b = endpoints(seg)
    u = travel(seg, side)
    return a if b @ u >= a @ u else b


def closest_point(seg: WallSegment) -> np.ndarray:
    a, b = endpoints(seg)
    ab = b - a
    l2 = float(ab @ ab)
    t = 0.0 if l2 == 0 else min(1.0, max(0.0, float(-a @ ab) / l2))
    return a + t * ab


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
        d = float(np.hypot(*c)) + ALONG_WEIGHT * abs(math.atan2(u[1], u[0]))
        if best is None or d < best[0]:
            best = (d, i)
    return None if best is None else best[1]


@dataclass
class Concave:
    """The followed wall meets a wall ahead that turns away from the followed side."""

    front: int
    """Index of the front wall in Walls.segments."""
    corner: np.ndarray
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
    best: Concave | None = None
    away = -1.0 if side == "left" else 1.0
    for i, t in enumerate(walls.segments):
        if i == followed or not usable(t):
            continue
        u_t = travel(t, side)
        turn = math.atan2(cross(u_s, u_t), float(u_s @ u_t))
        if not (math.radians(20) < turn * away < math.radians(170)):
            continue
        c = intersect(n_s, s.r, normal(t), t.r)
        if c is None or c @ u_s <= 0.0:
            continue
        if float(np.hypot(*(c - forward_end(s, side)))) > end_tolerance or point_segment_distance(c, t) > tolerance:
            continue
        far = max(endpoints(t), key=lambda q: float(np.hypot(*(q - c))))
        if float(far @ n_s) > s.r - 0.1:
            continue  # it runs from the wall line away from the car: a door jamb, not a wall ahead
        if best is None or c @ u_s < best.corner @ u_s:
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
        u_t = travel(t, side)
        inward = min(float(q @ n_s) for q in endpoints(t)) < s.r - 0.1
        if math.atan2(cross(u_s, u_t), float(u_s @ u_t)) * away > math.radians(20) and inward:
            continue  # a wall ahead reaching in toward the car is a corner's front wall, not a door
        for q in endpoints(t):
            gap = float((q - end) @ u_s)
            if abs(float(q @ n_s) - s.r) <= tolerance and 0.1 < gap <= max_gap:
                return i
    return None


def fillet(p: np.ndarray, u_in: np.ndarray, u_out: np.ndarray, radius: float, step: float = 0.05) -> np.ndarray:
    """Points of the arc of ``radius`` tangent to the line into ``p`` along u_in and out along u_out."""
    turn = math.atan2(cross(u_in, u_out), float(u_in @ u_out))
    if abs(turn) < 1e-3:
        return p[None, :]
    tangent = radius * math.tan(abs(turn) / 2.0)
    start = p - tangent * u_in
    left = np.array([-u_in[1], u_in[0]])
    centre = start + math.copysign(radius, turn) * left
    a0 = math.atan2(*(start - centre)[::-1])
    n = max(2, int(abs(turn) * radius / step) + 1)
    a = a0 + np.linspace(0.0, turn, n)
    return np.column_stack((centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)))
