"""Our controller: pure pursuit on a path built from the walls, look-ahead scheduled by speed.

Each cycle the walls of one scan become a path in the laser frame. What the path bends round is
perception's wall scene (``Walls.scene_left/right``, services/perception/scene.py), and only its
*confirmed* events (persisted over scans or distance): pursuit does not find corners itself.
  * the followed wall (the scene's segment on that side) offset by d_t toward the car;
  * a concave corner (a wall ahead meeting the followed wall) joins that line to the front wall's
    offset line with an arc the car can drive (radius 1.15 R_turn, wider above 2 m/s);
  * a convex corner (the scene's wall end, within ``convex_range``: the wall turns away, as in a
    left turn while following the left wall) joins it, with the same arc, to the offset of the wall
    that starts at the end, or to a perpendicular one when that wall is not seen yet;
  * a doorway (the scene's end of kind doorway) is driven straight past;
  * a step in the followed wall toward the car (a short face from which the wall runs on) is
    crossed by moving over to the new line at ``step_slope`` (mode ``jog``), not turned at;
  * no followed wall: if it was there less than HOLD_S ago, keep the last steering (perception
    flickers at corners; a wall missing for one scan never gives full lock);
  * no followed wall for longer, but a wall nearer ahead than R_turn + d_t: the report's hard
    turn (it needs only Walls.front_distance, so it survives perception losing a corner's walls);
  * else seek the nearest wall not behind the car (on the followed side
    first) by following its offset line; nothing at all in view: drive straight (no spiralling).
Two checks on the path's room (its distance to every segment of the scan, clutter included):
a path heading toward the followed side (round a wall's end, along a wall turned that way) is
taken only if the car fits along it and ``turn_room`` beyond, else the car drives on past the
opening parallel to the wall across the way (mode ``pass``): niches, bays and cluttered side
openings are no corners; and clutter standing in the path beyond the stopping distance moves the
path away from the wall by up to ``avoid_shift`` (mode ``...+nudge``).
The rear axle then pursues the point one look-ahead L = L0 + v * T (at most L_max) along that
path: curvature 2 y / |g|^2 in the rear-axle frame. While a corner arc is within reach the
look-ahead is capped (``pursuit_corner_lookahead``): a long look-ahead cuts the arc, which at a
convex corner means driving at the corner itself. One path model covers straights, both corner
kinds at any angle and open space, so there are no mode switches to tune.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from schemas import car
from schemas.envelope import ENVELOPE
from schemas.messages import ControllerState, DriveCommand, Walls, WallScene
from schemas.params import ControllerParams
from services import wall_geometry as wg
from services.perception.scene import scene_of
from services.wall_geometry import Vec
from services.controller.common import away_sign, outputs, r_turn

ARC_FACTOR = 1.15
"""Path arcs are this much wider than the car's tightest turn, leaving steering in reserve."""
ARC_SPEED = 2.0
"""Above this speed (m/s) the arcs widen in proportion: pure pursuit enters an arc late by about
the same distance at any speed, so a faster car needs a gentler arc (at 3 m/s, 1.5x)."""
TURN_MARGIN_M = 0.15
"""Room (m) left beside the car's half width along a turn toward the followed side."""
ROOM_M = 0.5 * car.CAR_WIDTH_M + TURN_MARGIN_M
"""How near (m) to the path's centre line nothing may be: the turn check's and the sidestep's bound."""
PASS_HYSTERESIS_M = 0.1
"""Once driving on past an opening, the turn into it needs this much more room (m): a clearance
near the bound does not flip the plan scan to scan."""
HOLD_S = 0.3
"""A followed wall missing for up to this long (scan clock) keeps the last steering."""
BEHIND_M = 3.0
AHEAD_M = 8.0


def _rotate_toward(u: Vec, side: str) -> Vec:
    """u turned 90 degrees toward the followed side."""
    return (-u[1], u[0]) if side == "left" else (u[1], -u[0])


def seek_target(walls: Walls, side: str) -> int | None:
    """The wall to approach with none on the followed side: the nearest long one on that side of
    the car, else the nearest long one anywhere."""
    sign = 1.0 if side == "left" else -1.0
    best: tuple[bool, float, int] | None = None
    for i, s in enumerate(walls.segments):
        if not wg.usable(s) or max(s.x0, s.x1) < 0.0:
            continue  # clutter, or wholly behind the car
        closest = wg.closest_point(s)
        key = (not (sign * closest[1] > 0.0), wg.norm(closest), i)
        if best is None or key < best:
            best = key
    return None if best is None else best[2]


JOG_MAX_M = 1.5
"""A wall ahead no longer than this (m) from which a wall parallel to the followed one runs on is
the face of a step in the wall (a jog): the car moves over to the new wall's line, it does not
turn a corner onto the face's line."""


def _jog(walls: Walls, followed: int, front: int, side: str, d: float, corner: Vec, slope: float) -> tuple[list[Vec], str, tuple[float, float]] | None:
    """The path across a step in the followed wall toward the car, or None when ``front`` is a
    real wall ahead. A step: a wall ahead at most JOG_MAX_M long from whose far end a wall parallel
    to the followed one runs on (within 15 degrees, starting within 0.4 m of it), or, with that wall
    not seen, whose far end stays beside the car's line (less than ``d`` in from the wall's).
    The path runs along the old wall's offset line, then over to the new wall's at ``slope``
    lateral metres per metre (ControllerParams.step_slope), reaching it at the step."""
    s, t = walls.segments[followed], walls.segments[front]
    if t.length() > JOG_MAX_M:
        return None
    u, n = wg.travel(s, side), wg.normal(s)
    far = max(wg.endpoints(t), key=lambda q: wg.distance(q, corner))
    resumes = any(
        i not in (followed, front) and wg.usable(w) and abs(wg.angle_between(u, wg.travel(w, side))) <= math.radians(15.0)
        and wg.distance(wg.rear_end(w, side), far) <= 0.4 for i, w in enumerate(walls.segments))
    depth = s.r - wg.dot(far, n)
    if not resumes and depth >= d:
        return None
    # The new wall's line: parallel to the old one through the face's far end (the short piece
    # seen of the new wall says little about its direction; the old wall's is well measured).
    foot, foot2, u2 = wg.scale(s.r - d, n), wg.scale(s.r - depth - d, n), u
    shift = abs(wg.dot(wg.sub(foot2, foot), n))
    if abs(wg.dot(foot2, n)) <= abs(wg.dot(foot, n)):
        # The car is already nearer the new wall's line than the old one's (it starts beside the
        # step, or is moving over): that line is the path.
        return [wg.along(foot2, -BEHIND_M, u2), wg.along(foot2, AHEAD_M, u2)], "jog", (math.inf, math.inf)
    at = wg.dot(corner, u)
    p1 = wg.along(foot, at - wg.dot(foot, u) - max(0.5, shift / slope), u)
    p2 = wg.along(foot2, at - wg.dot(foot2, u2), u2)
    poly = [wg.along(foot, -BEHIND_M, u), p1, p2, wg.along(p2, AHEAD_M, u2)]
    lengths = cumulative_lengths(poly)
    return poly, "jog", (lengths[1], lengths[2])


def cumulative_lengths(poly: list[Vec]) -> list[float]:
    """Arc length at each vertex of the polyline."""
    out, total = [0.0], 0.0
    for (ax, ay), (bx, by) in zip(poly, poly[1:]):
        total += math.hypot(bx - ax, by - ay)
        out.append(total)
    return out


def build_path(walls: Walls, scene: WallScene, p: ControllerParams) -> tuple[list[Vec], str, tuple[float, float]]:
    """(polyline of (x, y) vertices, mode, (start, end) arc length of the corner arc or (inf, inf)).
    The corner and the wall end are perception's (``scene``), acted on only once confirmed."""
    side, d = p.side, p.desired_distance
    s = walls.segments[scene.segment]
    n, u = wg.normal(s), wg.travel(s, side)
    foot = wg.scale(s.r - d, n)
    rho = ARC_FACTOR * r_turn(p) * max(1.0, p.speed / ARC_SPEED)
    start = wg.along(foot, -BEHIND_M, u)
    if not wg.usable(s):
        # Two walls fitted as one (a corner seen obliquely): its line is a chamfer across the
        # corner, a fair path on its own; its ends are no corner to plan around.
        return [start, wg.along(foot, AHEAD_M, u)], "chamfer", (math.inf, math.inf)
    corner = scene.corner if scene.corner is not None and scene.corner.confirmed else None
    end_event = scene.end if scene.end is not None and scene.end.confirmed else None
    end = (end_event.x, end_event.y) if end_event is not None else (math.inf, math.inf)
    wall_ends = end_event is not None and wg.norm(end) < p.convex_range
    pivot, u_out, mode = None, None, "follow"
    if corner is not None and 0 <= corner.other < len(walls.segments) and (not wall_ends or wg.dot((corner.x, corner.y), u) <= wg.dot(end, u) + 1.0):
        t = walls.segments[corner.other]
        jog = _jog(walls, scene.segment, corner.other, side, d, (corner.x, corner.y), p.step_slope) if p.step_slope > 0 else None
        if jog is not None:
            return jog
        pivot = wg.intersect(n, s.r - d, wg.normal(t), t.r - d)
        u_out, mode = wg.travel(t, side), "concave"
    elif wall_ends and end_event.kind == "doorway":
        mode = "doorway"
    elif wall_ends:
        u_out = _rotate_toward(u, side)
        pivot = wg.add(wg.sub(end, wg.scale(d, n)), wg.scale(d, u))
        if 0 <= end_event.other < len(walls.segments):
            t = walls.segments[end_event.other]
            meet = wg.intersect(n, s.r - d, wg.normal(t), t.r - d)
            if meet is not None:
                pivot, u_out = meet, wg.travel(t, side)
        mode = "convex"
    if pivot is None:
        return [start, wg.along(foot, AHEAD_M, u)], mode, (math.inf, math.inf)
    arc = wg.fillet(pivot, u, u_out, rho)
    poly = [start, *arc, wg.along(arc[-1], AHEAD_M, u_out)]
    lengths = cumulative_lengths(poly)
    return poly, mode, (lengths[1], lengths[-2])


def clearance(poly: list[Vec], walls: Walls, s_from: float, length: float, step: float = 0.1) -> float:
    """Smallest distance (m) from the path between arc lengths ``s_from`` and ``s_from + length``
    (sampled every ``step``) to any segment of the scan, clutter included: how much room the car
    has along it."""
    return float(clearances(poly, walls, s_from, length, step).min())


def clearances(poly: list[Vec], walls: Walls, s_from: float, length: float, step: float = 0.1) -> np.ndarray:
    """Distance (m) from each path sample (every ``step`` from ``s_from``) to the nearest segment
    of the scan. One numpy pass over samples x segments: it runs a few times per scan."""
    if not walls.segments:
        return np.full(max(1, int(length / step)) + 1, math.inf)
    cum = np.asarray(cumulative_lengths(poly))
    pts = np.asarray(poly, dtype=float)
    s = s_from + step * np.arange(max(1, int(length / step)) + 1)
    k = np.minimum(np.maximum(np.searchsorted(cum, s, side="right") - 1, 0), len(cum) - 2)
    t = (s - cum[k]) / np.maximum(cum[k + 1] - cum[k], 1e-12)  # beyond the end: extrapolated along the last piece
    qx = (pts[k, 0] + t * (pts[k + 1, 0] - pts[k, 0]))[:, None]  # samples down, segments across
    qy = (pts[k, 1] + t * (pts[k + 1, 1] - pts[k, 1]))[:, None]
    g = np.array([(w.x0, w.y0, w.x1 - w.x0, w.y1 - w.y0) for w in walls.segments]).T
    ax, ay, bx, by = g[0], g[1], g[2], g[3]
    rx, ry = qx - ax, qy - ay
    u = np.minimum(np.maximum((rx * bx + ry * by) / np.maximum(bx * bx + by * by, 1e-12), 0.0), 1.0)
    gx, gy = rx - u * bx, ry - u * by
    return np.sqrt((gx * gx + gy * gy).min(axis=1))


def project(poly: list[Vec], point: Vec) -> tuple[float, Vec, Vec]:
    """(arc length, closest point, unit tangent) of the polyline point nearest ``point``.

    Written out in scalars: a corner arc makes the path some 40 pieces long, and this runs twice
    per scan."""
    px, py = point
    best_d2, best_k, best_t, best_s0 = math.inf, 0, 0.0, 0.0
    s0 = 0.0
    for k, ((ax, ay), (bx, by)) in enumerate(zip(poly, poly[1:])):
        abx, aby = bx - ax, by - ay
        l2 = abx * abx + aby * aby
        t = ((px - ax) * abx + (py - ay) * aby) / (l2 if l2 > 0 else 1.0)
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
        gx, gy = ax + t * abx - px, ay + t * aby - py
        d2 = gx * gx + gy * gy
        if d2 < best_d2:
            best_d2, best_k, best_t, best_s0 = d2, k, t, s0
        s0 += math.sqrt(l2)
    a, b = poly[best_k], poly[best_k + 1]
    ab = wg.sub(b, a)
    seg_len = math.sqrt(wg.dot(ab, ab))
    return best_s0 + best_t * seg_len, wg.along(a, best_t, ab), wg.scale(1.0 / max(seg_len, 1e-12), ab)


def point_at(poly: list[Vec], s: float) -> Vec:
    """The point at arc length ``s``, extrapolated along the last piece beyond the end."""
    cum = cumulative_lengths(poly)
    seg = [b - a for a, b in zip(cum, cum[1:])]
    k = min(max(bisect.bisect_right(cum, s) - 1, 0), len(seg) - 1)
    while seg[k] <= 1e-12 and k > 0:
        k -= 1
    u = wg.scale(1.0 / max(seg[k], 1e-12), wg.sub(poly[k + 1], poly[k]))
    return wg.along(poly[k], s - cum[k], u)


def _turns_toward(poly: list[Vec], side: str, s_from: float, length: float, min_turn: float = math.radians(30.0)) -> bool:
    """Some piece of the path between arc lengths ``s_from`` and ``s_from + length`` heads at
    least ``min_turn`` toward the followed side of the car's heading."""
    sign = 1.0 if side == "left" else -1.0
    cum = cumulative_lengths(poly)
    for (ax, ay), (bx, by), c0, c1 in zip(poly, poly[1:], cum, cum[1:]):
        if c1 < s_from or c0 > s_from + length or c1 - c0 < 1e-9:
            continue
        if sign * math.atan2(by - ay, bx - ax) >= min_turn:
            return True
    return False


def _straight_on(walls: Walls, side: str) -> list[Vec]:
    """The path past an opening: through the laser, parallel to the wall on the other side when
    one is seen within 45 degrees of the car's heading (the corridor's direction), else straight
    ahead."""
    other = "right" if side == "left" else "left"
    u: Vec = (1.0, 0.0)
    scene = walls.scene(other)
    if scene is not None and 0 <= scene.segment < len(walls.segments) and wg.usable(walls.segments[scene.segment]):
        t = wg.travel(walls.segments[scene.segment], other)
        if t[0] > math.cos(math.radians(45.0)):
            u = t
    return [wg.scale(-BEHIND_M, u), wg.scale(AHEAD_M, u)]


CLEARANCE_STEP_M = 0.1
"""Spacing (m) of the path samples ``clearances`` measures."""
NUDGE_STEP_M = 0.15
"""Lateral steps (m) tried when clutter stands in the path."""


def _around_clutter(poly: list[Vec], walls: Walls, p: ControllerParams, s_rear: float, lookahead: float,
                    scene: WallScene) -> tuple[list[Vec], float] | None:
    """The path moved sideways, away from the followed wall, by the least multiple of
    NUDGE_STEP_M (at most ``avoid_shift``) that clears what stands in it within the look-ahead
    and a car length: (path, shift), or None when the path is clear or no shift clears it.

    Real walls have things standing out of them (bins, bike racks, cabinets, a trolley): a path
    at d_t from the wall's line runs into them, and safety would hold the car there for good. The
    shift is re-chosen every scan, so the car comes back to its line once past. Only what is
    seen farther than the car's stopping distance (plus a car length) is driven round: something
    that appears nearer is for safety to stop for, not for a last-moment swerve."""
    horizon = lookahead + car.CAR_LENGTH_M
    start = max(0.0, s_rear)
    gaps = clearances(poly, walls, start, horizon)
    blocked = np.flatnonzero(gaps < ROOM_M)
    if blocked.size == 0:
        return None
    if blocked[0] * CLEARANCE_STEP_M < ENVELOPE.stopping_distance(p.speed) + car.CAR_LENGTH_M:
        return None  # nearer than the car could stop: something that stepped in (a foot), safety's to stop for, not to swerve round
    n = wg.normal(walls.segments[scene.segment]) if 0 <= scene.segment < len(walls.segments) else (0.0, 1.0 if p.side == "left" else -1.0)
    k = 1
    while k * NUDGE_STEP_M <= p.avoid_shift + 1e-9:
        shift = k * NUDGE_STEP_M
        moved = [wg.sub(q, wg.scale(shift, n)) for q in poly]
        if clearance(moved, walls, start, horizon) >= ROOM_M:
            return moved, shift
        k += 1
    return None


class PursuitController:
    name = "pursuit"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._last: tuple[float, float] | None = None
        """(stamp, steering) of the last cycle that had a wall on the followed side."""
        self._passing = False
        """The last cycle drove on past an opening: a turn toward it now needs PASS_HYSTERESIS_M more room."""

    def update(self, walls: Walls, p: ControllerParams) -> tuple[DriveCommand, ControllerState]:
        scene = scene_of(walls, p.side)
        seeking = scene is None
        if seeking and self._last is not None and 0.0 < walls.stamp - self._last[0] <= HOLD_S:
            # The followed wall vanished from one scan to the next (perception flicker at a
            # corner, a glass pane, a step): keep steering as planned rather than replan from
            # whatever else is seen, and never swing to full lock on one missing scan.
            return outputs(self.name, walls, p, "hold", self._last[1])
        if seeking and walls.front_distance < r_turn(p) + p.desired_distance:
            # No wall to plan along for longer than HOLD_S but one close ahead (perception lost
            # the corner's walls): the report's hard turn, which needs only the front distance.
            return outputs(self.name, walls, p, "corner", away_sign(p.side) * p.max_steering)
        if seeking:
            index = seek_target(walls, p.side)
            if index is not None:
                scene = WallScene.model_construct(side=p.side, segment=index, corner=None, end=None)
        if scene is None:
            return outputs(self.name, walls, p, "open", 0.0)
        poly, mode, (arc_start, arc_end) = build_path(walls, scene, p)
        if seeking:
            mode = "seek"
        lookahead = min(p.pursuit_lookahead + p.speed * p.pursuit_lookahead_time, p.pursuit_lookahead_max)
        rear = (-car.LIDAR_X_OFFSET_M, 0.0)
        s_rear, _, _ = project(poly, rear)
        beyond = (max(arc_end - s_rear, lookahead) if math.isfinite(arc_end) else lookahead) + p.turn_room
        toward = p.turn_room > 0 and _turns_toward(poly, p.side, s_rear, beyond)
        passing, self._passing = self._passing and toward, False
        if toward:
            # A path heading toward the followed side goes into whatever the wall's end opens
            # onto: a corridor, or a niche, a pocket, a cluttered room. Take it only where the
            # car fits along the turn and ``turn_room`` beyond it; else drive on past the opening,
            # parallel to the wall across the way.
            if clearance(poly, walls, max(0.0, s_rear), beyond) < ROOM_M + (PASS_HYSTERESIS_M if passing else 0.0):
                straight = _straight_on(walls, p.side)
                if clearance(straight, walls, BEHIND_M, lookahead + p.turn_room) >= ROOM_M:
                    poly, mode, (arc_start, arc_end) = straight, "pass", (math.inf, math.inf)
                    s_rear, _, _ = project(poly, rear)
                    self._passing = True
        planned = poly
        if p.avoid_shift > 0 and mode not in ("seek",):
            nudged = _around_clutter(poly, walls, p, s_rear, lookahead, scene)
            if nudged is not None:
                poly, _ = nudged
                mode = f"{mode}+nudge"
        in_turn = s_rear + lookahead >= arc_start and s_rear <= arc_end
        if in_turn and p.pursuit_corner_lookahead > 0:
            lookahead = min(lookahead, p.pursuit_corner_lookahead)
        goal = point_at(poly, s_rear + lookahead)
        g = wg.sub(goal, rear)
        curvature = 2.0 * g[1] / max(wg.dot(g, g), 1e-6)
        _, closest, tangent = project(poly, (0.0, 0.0))
        heading_error = math.atan2(tangent[1], tangent[0])
        steering = math.atan(p.wheelbase * curvature) + p.pursuit_angle_kp * heading_error
        if planned is not poly:
            _, closest, tangent = project(planned, (0.0, 0.0))  # the error is to the wall's line, not the nudged one
        lateral = -wg.cross(tangent, closest)  # > 0: the laser is left of the path
        distance_error = lateral if p.side == "left" else -lateral
        if not seeking:
            self._last = (walls.stamp, steering)
        speed = p.speed
        if p.corner_speed > 0 and in_turn:
            speed = min(speed, p.corner_speed)
        return outputs(
            self.name, walls, p, mode, steering, speed=speed, distance_error=distance_error,
            angle_error=heading_error, target=(float(goal[0]), float(goal[1])),
        )
