"""Pure geometry for the dashboard's top-down view: laser-frame data into the display frame.

The display frame is the map frame when the simulator's ground truth gives the pose of the rear
axle, otherwise the car frame (rear axle at the origin, x forward). Everything here is numpy over
schema objects, no viser and no zenoh, so it is tested on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from schemas import car
from schemas.messages import LaserScan, Pose, Walls, WallSegment

ORIGIN = Pose(x=0.0, y=0.0, yaw=0.0)


def ground_hit(origin, direction) -> tuple[float, float] | None:
    """Where a view ray (a click's, in the display frame) meets the ground plane z = 0: the
    display-frame point (x, y) m the page draws there; None if the ray points away from it."""
    oz, dz = float(origin[2]), float(direction[2])
    if abs(dz) < 1e-9 or -oz / dz <= 0:
        return None
    t = -oz / dz
    return float(origin[0]) + t * float(direction[0]), float(origin[1]) + t * float(direction[1])


def laser_pose(pose: Pose) -> tuple[float, float, float]:
    """Pose of the laser (x, y, yaw) given the pose of the rear axle: it sits LIDAR_X_OFFSET_M ahead."""
    return (
        pose.x + car.LIDAR_X_OFFSET_M * math.cos(pose.yaw),
        pose.y + car.LIDAR_X_OFFSET_M * math.sin(pose.yaw),
        pose.yaw,
    )


def laser_to_display(x: np.ndarray, y: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Points in the laser frame -> display frame, for a car whose rear axle is at ``pose``."""
    lx, ly, yaw = laser_pose(pose)
    c, s = math.cos(yaw), math.sin(yaw)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return lx + c * x - s * y, ly + s * x + c * y


def body_to_display(x: np.ndarray, y: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Points in the car's body frame (rear axle origin) -> display frame."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return pose.x + c * x - s * y, pose.y + s * x + c * y


def scan_points(scan: LaserScan, pose: Pose, max_points: int = 4000) -> np.ndarray:
    """Valid returns of ``scan`` as (N, 2) display-frame points; invalid REP 117 readings dropped."""
    valid = scan.valid_mask()
    r = scan.ranges[valid].astype(np.float64)
    a = scan.angles()[valid]
    if r.size > max_points:
        keep = np.linspace(0, r.size - 1, max_points).astype(np.int64)
        r, a = r[keep], a[keep]
    x, y = laser_to_display(r * np.cos(a), r * np.sin(a), pose)
    return np.stack([x, y], axis=1)


def front_segment(walls: Walls, front_width: float) -> int | None:
    """Index of the nearest segment that crosses the corridor straight ahead (|y| <= width/2, x > 0)."""
    half = front_width / 2.0
    best, best_x = None, math.inf
    for i, s in enumerate(walls.segments):
        xs = _corridor_hits(s, half)
        if xs is not None and xs < best_x:
            best, best_x = i, xs
    return best


def _corridor_hits(s: WallSegment, half: float) -> float | None:
    """Smallest x > 0 where the segment lies inside the corridor |y| <= half, or None."""
    x0, y0, x1, y1 = s.x0, s.y0, s.x1, s.y1
    if y0 == y1:
        if abs(y0) > half:
            return None
        lo = min(x0, x1)
        hi = max(x0, x1)
        return max(lo, 1e-9) if hi > 0 else None
    # Clip the segment to |y| <= half.
    t_a, t_b = sorted(((-half - y0) / (y1 - y0), (half - y0) / (y1 - y0)))
    t0, t1 = max(0.0, t_a), min(1.0, t_b)
    if t0 > t1:
        return None
    xa, xb = x0 + t0 * (x1 - x0), x0 + t1 * (x1 - x0)
    hi = max(xa, xb)
    if hi <= 0:
        return None
    return max(min(xa, xb), 1e-9)


def segment_roles(walls: Walls, side: str, front_width: float = car.CAR_WIDTH_M) -> list[str]:
    """Role of every segment: "followed" (the controller's side), "other_side", "front" or "other"."""
    roles = ["other"] * len(walls.segments)
    front = front_segment(walls, front_width)
    if front is not None:
        roles[front] = "front"
    for wall in (walls.left, walls.right):
        if wall is not None and 0 <= wall.segment < len(roles):
            roles[wall.segment] = "followed" if wall.side == side else "other_side"
    return roles


@dataclass(frozen=True)
class SceneMark:
    """One marker of the wall scene: what the laws that plan round corners act on once confirmed."""

    slot: str
    """"corner" (a concave corner ahead) or "wall_end" (the followed wall's end: convex or doorway)."""
    x: float
    """x of the corner point or the wall's end, m, laser frame."""
    y: float
    """y of that point, m, laser frame."""
    kind: str
    """The event's kind: concave, convex or doorway."""
    confirmed: bool
    label: str
    """Kind and persistence, e.g. "doorway 3 scans 75%" or "concave confirmed"."""


def scene_marks(walls: Walls, side: str) -> list[SceneMark]:
    """The followed side's scene events (Walls.scene_left/right), the markers both UIs draw: the
    scene is the one owner of corners, wall ends and doorways, so the page shows what the car acts on."""
    scene = walls.scene(side)  # type: ignore[arg-type]
    marks = []
    for slot, event in (("corner", None if scene is None else scene.corner), ("wall_end", None if scene is None else scene.end)):
        if event is None:
            continue
        persisted = "confirmed" if event.confirmed else f"{event.scans} scans {event.confidence:.0%}"
        marks.append(SceneMark(slot, float(event.x), float(event.y), event.kind, bool(event.confirmed), f"{event.kind} {persisted}"))
    return marks


def desired_line(walls: Walls, side: str, desired: float) -> np.ndarray | None:
    """The followed segment shifted towards the car by the desired distance: where the laser
    should run. (2, 2) laser-frame endpoints, or None without a followed wall."""
    wall = walls.followed(side)  # type: ignore[arg-type]
    if wall is None or not 0 <= wall.segment < len(walls.segments):
        return None
    s = walls.segments[wall.segment]
    nx, ny = math.cos(s.theta), math.sin(s.theta)
    shift = min(desired, s.r)
    return np.array([[s.x0 - shift * nx, s.y0 - shift * ny], [s.x1 - shift * nx, s.y1 - shift * ny]])


def rectangle(x0: float, x1: float, half_width: float) -> np.ndarray:
    """Closed outline (5, 2) of the box x0..x1, |y| <= half_width."""
    return np.array([[x0, -half_width], [x1, -half_width], [x1, half_width], [x0, half_width], [x0, -half_width]])


def footprint() -> np.ndarray:
    """The car's outline in the body frame (rear axle origin)."""
    rear = -car.CAR_REAR_OVERHANG_M
    return rectangle(rear, rear + car.CAR_LENGTH_M, car.CAR_WIDTH_M / 2.0)


def safety_box(length: float, width: float) -> np.ndarray:
    """The safety box outline in the laser frame: ahead of the laser, ``width`` wide (margins included)."""
    return rectangle(0.0, max(length, 1e-3), width / 2.0)


def planned_arc(steering: float, wheelbase: float = car.WHEELBASE_M, length: float = 1.5, n: int = 24) -> np.ndarray:
    """Path of the rear axle (body frame) for ``length`` metres at a constant steering angle."""
    s = np.linspace(0.0, length, n)
    k = math.tan(steering) / wheelbase
    if abs(k) < 1e-6:
        return np.stack([s, np.zeros_like(s)], axis=1)
    return np.stack([np.sin(k * s) / k, (1.0 - np.cos(k * s)) / k], axis=1)


def grid_segments(centre: tuple[float, float], span: float, step: float, skip_every: int = 0, z: float = 0.0) -> np.ndarray:
    """The lines of a square grid, (N, 2, 3) segments: every ``step`` m on the map frame's axes
    (whole multiples of ``step``), across a ``span``-metre square centred on ``centre``;
    ``skip_every`` = k leaves out every k-th line (a coarser grid draws those)."""
    half = span / 2.0
    segs = []
    for axis in (0, 1):
        lo, hi = centre[axis] - half, centre[axis] + half
        k0, k1 = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
        for k in range(k0, k1 + 1):
            if skip_every and k % skip_every == 0:
                continue
            at = k * step
            a, b = (at, centre[1 - axis] - half), (at, centre[1 - axis] + half)
            segs.append((a, b) if axis == 0 else (a[::-1], b[::-1]))
    out = np.zeros((len(segs), 2, 3), dtype=np.float32)
    if segs:
        out[:, :, :2] = np.asarray(segs, dtype=np.float32)
    out[:, :, 2] = z
    return out


def polyline_segments(points: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(N, 2) polyline -> (N-1, 2, 3) line segments for viser."""
    p = np.asarray(points, dtype=np.float32).reshape(-1, 2)
    if len(p) < 2:
        return np.zeros((0, 2, 3), dtype=np.float32)
    seg = np.zeros((len(p) - 1, 2, 3), dtype=np.float32)
    seg[:, 0, :2] = p[:-1]
    seg[:, 1, :2] = p[1:]
    seg[:, :, 2] = z
    return seg
