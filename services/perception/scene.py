"""The wall scene: the one place that decides what the car steers by.

Per side, from one scan's segments: the wall to follow (``side_wall``), a concave corner ahead
(``concave_corner``), and the followed wall's forward end, which is a doorway when the wall resumes
on its line within ``door_gap`` (``continuation``) and a convex corner otherwise. A new end must also
be confirmed on the raw points (``walls_from_fits.wall_end``: the surface really stops there, it is not an
occlusion, a 0.2 m jog or the range limit) before it is reported at all.

``SceneTracker`` gives each event persistence: it is matched scan to scan by position, counts the
scans it has been seen and how far the car has closed on it (its range shrinking: speed-aware
without odometry), survives ``scene_coast_scans`` missing scans (a confirmed one ``scene_hold_scans``, moving on with
the car meanwhile), and is ``confirmed`` once seen
``scene_persist_scans`` scans running or over ``scene_persist_distance`` metres. Controllers act on
confirmed events only, so a wall missing from one scan, a step, a pillar or a one-scan flicker is
not a corner. The perception service, the in-process run and the tests keep one tracker per stream
of scans; ``scene_of`` answers for walls that came without a scene (old recordings, hand-built
walls), stateless, every event confirmed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from schemas.messages import FollowedWall, SceneEvent, Walls, WallScene
from schemas.params import PerceptionParams
from services.perception.geometry import fold_direction
from services.wall_geometry import (
    angle_between, closest_point, distance, dot, endpoints, forward_end, intersect, norm, normal, point_segment_distance,
    rear_end, sub, travel, usable, Vec,
)

ALONG_WEIGHT = 0.5
"""m/rad: how much a wall turned across the car counts as farther away (side_wall)."""
MATCH_M = 0.4
"""An event this near (m) to the one tracked last scan is the same event (the car moves at most
~0.1 m per scan at 40 Hz and 4 m/s)."""
RAW_END_MATCH_M = 0.6
"""A segment's forward end counts as the wall's end only if perception's raw-point check found the
end within this distance of it (a new event; a tracked one is followed by its segment)."""
GAP_S = 0.25
"""Scans further apart than this (s), or not advancing, start the tracking afresh."""
BEHIND_END_M = 1.0
"""An end up to this far behind the laser is still reported (the car is turning round it)."""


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


def concave_corner(walls: Walls, followed: int, side: str, tolerance: float = 0.6, end_tolerance: float = 1.0,
                   min_depth: float = 0.0) -> Concave | None:
    """The nearest wall ahead that meets the followed wall in a concave corner.

    A candidate turns away from the followed side by 20..170 degrees, reaches at least ``min_depth``
    in from the followed wall's line toward the car (less is a step in the wall), and the lines' meeting point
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
        if s.r - dot(far, n_s) < min_depth:
            continue  # it reaches in less than min_depth from the wall's line: a step (jog) in the wall, not a wall ahead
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




PIECE_ANGLE_RAD = math.radians(8.0)
PIECE_OFFSET_M = 0.12


def pieces(walls: Walls, followed: int) -> list[int]:
    """The followed segment and the usable segments on its line (within PIECE_ANGLE_RAD and
    PIECE_OFFSET_M): pieces of one wall."""
    s = walls.segments[followed]
    out = [followed]
    for i, t in enumerate(walls.segments):
        if i != followed and usable(t) and abs(math.remainder(t.theta - s.theta, 2 * math.pi)) <= PIECE_ANGLE_RAD and abs(t.r - s.r) <= PIECE_OFFSET_M:
            out.append(i)
    return out


@dataclass
class _Tracked:
    kind: str
    x: float
    y: float
    other: int
    scans: int = 1
    travelled: float = 0.0
    missing: int = 0
    line: tuple[float, float] | None = None
    """(theta, r) of the ``other`` wall when last seen: a coasting event finds it again by its line,
    not by a segment index of an older scan."""
    dx: float = 0.0
    dy: float = 0.0
    """Smoothed motion of the event per scan in the laser frame (the car's own motion, mirrored):
    a coasting event moves on by it."""


def _outgoing(walls: Walls, followed: int, side: str, end: tuple[float, float]) -> int:
    """The wall that starts at the followed wall's end and turns away from the followed side
    (the wall round a convex corner), -1 when it is not seen yet."""
    s = walls.segments[followed]
    u = travel(s, side)
    toward = 1.0 if side == "left" else -1.0
    for i, t in enumerate(walls.segments):
        if i == followed or not usable(t) or distance(rear_end(t, side), end) > 0.5:
            continue
        if math.radians(20) < toward * angle_between(u, travel(t, side)) < math.radians(170):
            return i
    return -1


def evidence(walls: Walls, side: str, followed: int, params: PerceptionParams,
             raw_end: tuple[float, float] | None | bool = True) -> tuple[tuple | None, tuple | None]:
    """One scan's (corner, end) on ``side`` as (kind, x, y, other) tuples, None where there is none.
    ``raw_end``: perception's raw-point end (x, y) of the followed wall or None, or True to take
    the segment's end as it is (walls without their scan)."""
    s = walls.segments[followed]
    corner = None
    if usable(s):
        # The followed wall is often fitted in collinear pieces, and which piece is the nearest
        # flickers scan to scan: the corner is looked for from every piece of the wall's line.
        best = None
        u = travel(s, side)
        for i in pieces(walls, followed):
            c = concave_corner(walls, i, side, min_depth=params.jog_depth)
            if c is not None and c.front not in pieces(walls, followed) and (best is None or dot(c.corner, u) < dot(best.corner, u)):
                best = c
        if best is not None:
            corner = ("concave", best.corner[0], best.corner[1], best.front)
    end = None
    e = forward_end(s, side)
    if usable(s) and dot(e, travel(s, side)) > -BEHIND_END_M:
        door = continuation(walls, followed, side, params.door_gap)
        raw_ok = raw_end is True or (isinstance(raw_end, tuple) and math.hypot(raw_end[0] - e[0], raw_end[1] - e[1]) <= RAW_END_MATCH_M)
        if door is not None:
            end = ("doorway", e[0], e[1], door)
        elif raw_ok:
            end = ("convex", e[0], e[1], _outgoing(walls, followed, side, e))
        else:
            end = ("unconfirmed", e[0], e[1], -1)  # a segment end the raw points do not confirm
    return corner, end


@dataclass
class SceneTracker:
    """Persistence of the scene's events, per side and slot (corner, end), scan to scan."""

    tracked: dict[tuple[str, str], _Tracked] = field(default_factory=dict)
    last_stamp: float | None = None
    stateless: bool = False
    """True: every event is confirmed at once (scene_of, for walls without a tracker)."""

    def reset(self) -> None:
        self.tracked.clear()

    def _step(self, key: tuple[str, str], seen: tuple | None, params: PerceptionParams, walls: Walls,
              may_start: bool = True) -> SceneEvent | None:
        old = self.tracked.get(key)
        segs = walls.segments
        if seen is not None and seen[0] == "unconfirmed":
            # Only a tracked end may continue on the segment's end alone (the raw check stops
            # confirming once the end is beside or behind the laser, while the car turns round it).
            # Its other segment is found again on this scan by its line: an index of the previous
            # scan's segments would name another wall here, or none (the codec refuses that).
            seen = (old.kind, seen[1], seen[2], _on_line(old, segs)) if old is not None and math.hypot(seen[1] - old.x, seen[2] - old.y) <= MATCH_M else None
            may_start = False
        if seen is None:
            if old is None:
                return None
            old.missing += 1
            confirmed = old.scans >= params.scene_persist_scans or self._event(old, params).confirmed
            # A confirmed corner or end does not vanish because a scan or a few lost it (a wall
            # fitted in other pieces, grazing returns): it is held, moving with the car, longer.
            if old.missing > (params.scene_hold_scans if confirmed else params.scene_coast_scans):
                del self.tracked[key]
                return None
            old.x, old.y = old.x + old.dx, old.y + old.dy
            old.other = _on_line(old, segs)
            return self._event(old, params, coasting=True)
        kind, x, y, other = seen
        if old is not None and old.kind == kind and math.hypot(x - old.x, y - old.y) <= MATCH_M:
            old.travelled += max(0.0, math.hypot(old.x, old.y) - math.hypot(x, y))
            old.scans += 1
            if old.missing == 0:
                old.dx, old.dy = 0.5 * (old.dx + x - old.x), 0.5 * (old.dy + y - old.y)
            old.x, old.y, old.other, old.missing = x, y, other, 0
            old.line = (segs[other].theta, segs[other].r) if 0 <= other < len(segs) else None
            return self._event(old, params)
        if not may_start:
            self.tracked.pop(key, None)
            return None
        self.tracked[key] = t = _Tracked(kind, x, y, other, line=(segs[other].theta, segs[other].r) if 0 <= other < len(segs) else None)
        return self._event(t, params)

    def _event(self, t: _Tracked, params: PerceptionParams, coasting: bool = False) -> SceneEvent:
        by_scans = t.scans / params.scene_persist_scans
        by_distance = t.travelled / params.scene_persist_distance if params.scene_persist_distance > 0 else 0.0
        confidence = 1.0 if self.stateless else min(1.0, max(by_scans, by_distance))
        confirmed = confidence >= 1.0
        if coasting:
            confidence *= 1.0 - t.missing / (max(params.scene_coast_scans, params.scene_hold_scans) + 1)
        return SceneEvent.model_construct(kind=t.kind, x=t.x, y=t.y, other=t.other, scans=t.scans, travelled=t.travelled,
                                          confidence=confidence, confirmed=confirmed)

    def update(self, walls: Walls, params: PerceptionParams, raw_ends: dict[str, tuple[float, float] | None] | None = None) -> Walls:
        """``walls`` with scene_left / scene_right filled in, and left / right set to the same
        picks: the side wall is decided here once, for every law and every view. ``raw_ends``: per
        side, perception's raw-point end (x, y) of the wall ``side_wall`` picks
        (``walls_from_fits.wall_end``); None: no raw check."""
        if self.last_stamp is not None and not 0.0 < walls.stamp - self.last_stamp <= GAP_S:
            self.reset()  # a gap, a repeat or a jump back (a reset simulator): what was tracked is gone
        self.last_stamp = walls.stamp
        scenes: dict[str, WallScene | None] = {}
        followed: dict[str, FollowedWall | None] = {}
        for side in ("left", "right"):
            k = side_wall(walls, side, params.side_window)
            if k is None and walls.followed(side) is not None:
                k = walls.followed(side).segment  # only poor fits on that side: take the best there is
            if k is None:
                for slot in ("corner", "end"):
                    self._step((side, slot), None, params, walls)
                scenes[side] = followed[side] = None
                continue
            followed[side] = _followed(walls, side, k)
            corner, end = evidence(walls, side, k, params, True if raw_ends is None else raw_ends.get(side))
            scenes[side] = WallScene.model_construct(side=side, segment=k, corner=self._step((side, "corner"), corner, params, walls),
                                                     end=self._step((side, "end"), end, params, walls))
        return walls.model_copy(update={"scene_left": scenes["left"], "scene_right": scenes["right"],
                                        "left": followed["left"], "right": followed["right"]})


def _followed(walls: Walls, side: str, k: int) -> FollowedWall:
    """Segment ``k`` as the followed wall on ``side``: its distance (m) and direction (rad)."""
    seg = walls.segments[k]
    if walls.followed(side) is not None and walls.followed(side).segment == k:
        return walls.followed(side)
    return FollowedWall.model_construct(side=side, distance=seg.r, angle=fold_direction(math.atan2(seg.y1 - seg.y0, seg.x1 - seg.x0)), segment=k)


def _on_line(t: "_Tracked", segs) -> int:
    """Index of this scan's usable segment on the tracked event's other line (within 0.2 rad and
    0.3 m), -1 if none or no line is known."""
    if t.line is None:
        return -1
    near = [(abs(math.remainder(s.theta - t.line[0], 2 * math.pi)) + abs(s.r - t.line[1]), i) for i, s in enumerate(segs)
            if usable(s) and abs(math.remainder(s.theta - t.line[0], 2 * math.pi)) <= 0.2 and abs(s.r - t.line[1]) <= 0.3]
    return min(near)[1] if near else -1


def scene_of(walls: Walls, side: str, params: PerceptionParams | None = None) -> WallScene | None:
    """The scene on ``side``: the one perception sent, or (walls without one: old recordings,
    hand-built walls) the same decisions on these segments alone, every event confirmed."""
    if walls.scene_left is not None or walls.scene_right is not None:
        return walls.scene(side)
    return SceneTracker(stateless=True).update(walls, params or PerceptionParams()).scene(side)
