"""From segments to Walls: the followed-wall candidates on both sides, the front distance, and the
raw-point check of where a side wall really ends (``wall_end``, which the wall scene uses).

Perception does not know which side the controller follows, so both ``left`` and ``right`` are
reported. Corners, wall ends and doorways are the wall scene's (scene.py), not decided here.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.messages import FollowedWall, LaserScan, Walls, trusted
from services.scan_health import forward_blind
from schemas.params import PerceptionParams
from services.perception.geometry import Fits, fold_direction, to_segments

MIN_WALL_LENGTH_M = 0.25
"""Shorter segments are kept in Walls.segments but never chosen as a followed wall."""
EDGE_ON_RATIO = 0.3
"""A segment whose line passes the laser nearer than this share of its closest point's distance is
seen edge-on."""
SAME_WALL_M = 0.15
"""Side-wall candidates this much farther than the nearest still compete: the longest one wins."""



def side_indices(f: Fits, window: float) -> tuple[int | None, int | None]:
    """Per side, the fallback candidate for the scene's side-wall pick (scene.side_wall, which
    makes the decision; this one is taken only when no usable segment lies on that side): of the
    segments at least MIN_WALL_LENGTH_M long whose point
    closest to the laser lies within ``window`` of +-90 deg, the longest of those within SAME_WALL_M
    of the nearest. Segments seen edge-on (their line passes the laser nearer than EDGE_ON_RATIO of
    their closest point's distance: mixed pixels at a range jump, a surface pointing at the car) are
    not walls to follow. Plain floats: a scan has tens of segments, too few for numpy to pay."""
    candidates: dict[str, list[tuple[float, float, int]]] = {"left": [], "right": []}
    half_pi = math.pi / 2
    for k, (x0, y0, x1, y1, r) in enumerate(zip(f.x0.tolist(), f.y0.tolist(), f.x1.tolist(), f.y1.tolist(), f.r.tolist())):
        dx, dy = x1 - x0, y1 - y0
        length2 = dx * dx + dy * dy
        if length2 < MIN_WALL_LENGTH_M * MIN_WALL_LENGTH_M:
            continue
        t = min(1.0, max(0.0, -(x0 * dx + y0 * dy) / length2))
        cx, cy = x0 + t * dx, y0 + t * dy
        d = math.hypot(cx, cy)
        if r < EDGE_ON_RATIO * d:
            continue
        bearing = math.atan2(cy, cx)
        if abs(bearing - half_pi) <= window:
            candidates["left"].append((d, length2, k))
        elif abs(bearing + half_pi) <= window:
            candidates["right"].append((d, length2, k))
    out: list[int | None] = []
    for side in ("left", "right"):
        c = candidates[side]
        if not c:
            out.append(None)
            continue
        nearest = min(d for d, _, _ in c)
        # Pieces of one wall lie at about the same distance: of those, the longest fits best.
        out.append(max((l2, k) for d, l2, k in c if d <= nearest + SAME_WALL_M)[1])
    return out[0], out[1]


WALL_END_LOOKAHEAD = 64
"""Points examined beyond a segment's end to find where its surface really stops."""


def follow_surface(points: np.ndarray, beam_index: np.ndarray, end_i: int, step: int, nx: float, ny: float, r: float,
                   params: PerceptionParams) -> int | None:
    """Index of the last point, from ``end_i`` on in direction ``step``, that still continues the
    wall's line (within ``3 * max_residual`` of it, no jump over ``max_gap`` or ``wall_end_beams``
    beams from the point before); None when the surface goes on for WALL_END_LOOKAHEAD points (the
    wall continues beyond the segment). Plain floats: the walk usually stops after a few points,
    so numpy over the whole look-ahead would cost more than it saves."""
    total = len(points)
    stop = max(-1, end_i - WALL_END_LOOKAHEAD - 1) if step < 0 else min(total, end_i + WALL_END_LOOKAHEAD + 1)
    span = slice(stop + 1, end_i + 1) if step < 0 else slice(end_i, stop)
    xs, ys, beams = points[span, 0].tolist(), points[span, 1].tolist(), beam_index[span].tolist()
    if step < 0:
        xs.reverse()
        ys.reverse()
        beams.reverse()
    tol, gap2, max_beams = 3.0 * params.max_residual, params.max_gap**2, params.wall_end_beams
    for j in range(1, len(xs)):
        x, y = xs[j], ys[j]
        dx, dy = x - xs[j - 1], y - ys[j - 1]
        if abs(x * nx + y * ny - r) > tol or dx * dx + dy * dy > gap2 or abs(beams[j] - beams[j - 1]) > max_beams:
            return end_i + (j - 1) * step
    if stop in (-1, total):
        return end_i + (len(xs) - 1) * step  # the surface runs to the edge of the scan
    return None


def wall_end(f: Fits, k: int, side: str, points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[float, float] | None:
    """The forward end (x, y) of the side wall, on its line, when the wall really stops there.

    The forward end is the run's first point on the left (beams sweep counter-clockwise) and its last
    point on the right. Methods trim runs (downsampling ends on a sample), so the surface is first
    followed past the run over points that stay on the wall's line (``follow_surface``). The wall
    stops when the next point beyond that is missing (more than ``wall_end_beams`` beams without a
    return) or lies more than ``max_gap`` away without being nearer (a nearer return is an object
    hiding the wall, not its end). An end at the range limit or behind the laser is not reported.
    """
    step = -1 if side == "left" else 1
    end_i = int(f.lo[k]) if side == "left" else int(f.hi[k])
    fx, fy = (float(f.x0[k]), float(f.y0[k])) if side == "left" else (float(f.x1[k]), float(f.y1[k]))
    if fx <= -params.max_gap or math.hypot(fx, fy) >= 0.95 * params.max_range:
        return None  # the forward end is behind the car, or at the range limit (followed on, it only gets farther)
    theta = float(f.theta[k])
    nx, ny, r = math.cos(theta), math.sin(theta), float(f.r[k])
    end = follow_surface(points, beam_index, end_i, step, nx, ny, r, params)
    if end is None:
        return None  # the wall goes on beyond the segment
    end_i = end
    nxt = end_i + step
    ex, ey = float(points[end_i, 0]), float(points[end_i, 1])
    if ex <= 0.0:
        return None
    end_range = math.hypot(ex, ey)
    if end_range >= 0.95 * params.max_range:
        return None
    if 0 <= nxt < len(points) and abs(int(beam_index[nxt]) - int(beam_index[end_i])) <= params.wall_end_beams:
        qx, qy = float(points[nxt, 0]), float(points[nxt, 1])
        if math.hypot(qx, qy) < end_range - params.max_gap:
            return None  # occluded
        if math.hypot(qx - ex, qy - ey) <= params.max_gap:
            return None  # the surface goes on (a concave bend, not an end)
    d = ex * nx + ey * ny - r  # report the end on the wall's line
    return ex - d * nx, ey - d * ny


def corridor_width(walls: Walls, min_length: float = 2.0, max_angle: float = math.radians(5.0)) -> float | None:
    """Width of the corridor the laser stands in: two segments at least ``min_length`` long,
    parallel within ``max_angle``, one on each side of the laser (their normals point opposite
    ways). The pair with the most total length wins; None when there is no such pair."""
    long_ = [s for s in walls.segments if s.length() >= min_length]
    best: tuple[float, float] | None = None
    for i, a in enumerate(long_):
        for b in long_[i + 1 :]:
            opposite = abs(math.remainder(a.theta - b.theta - math.pi, 2 * math.pi))
            if opposite <= max_angle:
                total = a.length() + b.length()
                if best is None or total > best[0]:
                    best = (total, a.r + b.r)
    return None if best is None else best[1]


def front_distance(points: np.ndarray, width: float) -> float:
    """Nearest point straight ahead within the car's width (m), inf when the way is open (the
    masked minimum with an initial inf: no gather of the points ahead, no separate any())."""
    if points.size == 0:
        return math.inf
    x = points[:, 0]
    ahead = np.abs(points[:, 1]) <= width / 2.0
    ahead &= x > 0.0
    return float(np.min(x, where=ahead, initial=math.inf))


def describe(scan: LaserScan, method: str, fits: Fits, points: np.ndarray, params: PerceptionParams) -> Walls:
    """Wrap a method's fits into Walls: segments, the front distance and the side-wall fallbacks
    (``side_indices``; the scene tracker then sets left/right to its own pick)."""
    sides: dict[str, FollowedWall | None] = {}
    for side, k in zip(("left", "right"), side_indices(fits, params.side_window)):
        if k is None:
            sides[side] = None
            continue
        x0, y0, x1, y1 = float(fits.x0[k]), float(fits.y0[k]), float(fits.x1[k]), float(fits.y1[k])
        direction = math.atan2(y1 - y0, x1 - x0)
        sides[side] = trusted(FollowedWall, side=side, distance=float(fits.r[k]), angle=fold_direction(direction), segment=k)
    return trusted(Walls, stamp=scan.stamp, seq=scan.seq, frame_id=scan.frame_id, method=method, segments=to_segments(fits),
                   left=sides["left"], right=sides["right"], front_distance=front_distance(points, params.front_width),
                   blind=forward_blind(scan))
