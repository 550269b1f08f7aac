"""Ground the LiDAR has seen free, kept over the last few metres: what a turn in place may sweep.

Why: backing out along the trail retraces ground known free, but it restores the heading the car
had, so a car caught at the end of a corridor is caught again. Turning round needs ground beside
and behind the car, and the rear 90 deg of the LiDAR is blind *now*; most of that ground was in
front of or beside the car a moment ago. So the memory keeps **keyframes**: a scan with the
odometry pose it was taken from (odom frame, REP 105), one per ``KEYFRAME_STEP_M`` driven or
``KEYFRAME_TURN_RAD`` turned, the newest ``KEYFRAMES``.

A point is **seen free** with clearance c when some keyframe's beam through it measured a return
(or none within its range, REP 117 +inf) at least c beyond it, and no return of any keyframe lies
within c of it. A beam with no measurement (NaN) or too close to measure (-inf) sees nothing free.
That is conservative twice: ground never in view is not free, and anything ever seen there stays an
obstacle for as long as its keyframe is kept (a foot that has walked away still blocks).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from schemas import car
from schemas.messages import LaserScan, Odometry

KEYFRAMES = 40
"""Keyframes kept: with ``KEYFRAME_STEP_M`` about 6 m of driving."""
KEYFRAME_STEP_M = 0.15
"""A new keyframe after the car has moved this far from the last one, m."""
KEYFRAME_TURN_RAD = math.radians(10.0)
"""... or turned this much, rad."""


@dataclass(frozen=True)
class Keyframe:
    x: float
    """LiDAR position, odom frame, m."""
    y: float
    yaw: float
    """LiDAR heading, odom frame, rad (CCW from x)."""
    angle_min: float
    """Bearing of beam 0 in the laser frame, rad."""
    angle_increment: float
    """rad per beam."""
    reach: np.ndarray
    """Per beam, how far the beam saw free, m: the return's range, ``range_max`` for no return
    (+inf), 0 for no measurement or too close (NaN, -inf, out of [range_min, range_max])."""
    hits: np.ndarray
    """(k, 2) returns of this keyframe, odom frame, m."""


def keyframe(scan: LaserScan, odom: Odometry) -> Keyframe:
    """``scan`` taken from the car at ``odom`` (rear axle) as a keyframe."""
    c, s = math.cos(odom.yaw), math.sin(odom.yaw)
    x, y = odom.x + car.LIDAR_X_OFFSET_M * c, odom.y + car.LIDAR_X_OFFSET_M * s
    r = np.asarray(scan.ranges, dtype=np.float64)
    valid = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
    reach = np.where(valid, r, np.where(np.isposinf(r), scan.range_max, 0.0))
    bearing = odom.yaw + scan.angle_min + np.arange(r.size) * scan.angle_increment
    hits = np.column_stack((x + r[valid] * np.cos(bearing[valid]), y + r[valid] * np.sin(bearing[valid])))
    return Keyframe(x, y, odom.yaw, scan.angle_min, scan.angle_increment, reach, hits)


class SeenGround:
    """The keyframes of the last few metres, and the question: is this ground seen free?"""

    def __init__(self) -> None:
        self.frames: deque[Keyframe] = deque(maxlen=KEYFRAMES)
        self._tree: cKDTree | None = None
        self._tree_size = -1

    def clear(self) -> None:
        self.frames.clear()
        self._tree, self._tree_size = None, -1

    def add(self, scan: LaserScan, odom: Odometry) -> bool:
        """Keep ``scan`` if the car has moved or turned enough since the last keyframe (or its
        geometry changed). Returns whether it was kept."""
        if self.frames:
            last = self.frames[-1]
            c, s = math.cos(odom.yaw), math.sin(odom.yaw)
            x, y = odom.x + car.LIDAR_X_OFFSET_M * c, odom.y + car.LIDAR_X_OFFSET_M * s
            turned = abs(math.remainder(odom.yaw - last.yaw, math.tau))
            if math.hypot(x - last.x, y - last.y) < KEYFRAME_STEP_M and turned < KEYFRAME_TURN_RAD:
                return False
        self.frames.append(keyframe(scan, odom))
        self._tree = None
        return True

    def _obstacles(self) -> cKDTree | None:
        if self._tree is None:
            hits = [f.hits for f in self.frames if len(f.hits)]
            self._tree = cKDTree(np.concatenate(hits)) if hits else None
        return self._tree

    def free(self, points: np.ndarray, clearance: float) -> np.ndarray:
        """Per point ((n, 2), odom frame, m): seen free with ``clearance`` m (module docstring)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        seen = np.zeros(len(points), dtype=bool)
        for f in self.frames:
            dx, dy = points[:, 0] - f.x, points[:, 1] - f.y
            dist = np.hypot(dx, dy)
            beam = np.rint((np.arctan2(dy, dx) - f.yaw - f.angle_min) % math.tau / f.angle_increment).astype(np.int64)
            inside = (beam >= 0) & (beam < f.reach.size)
            seen[inside] |= dist[inside] + clearance <= f.reach[beam[inside]]
        tree = self._obstacles()
        if tree is not None and seen.any():
            near, _ = tree.query(points[seen], k=1, distance_upper_bound=clearance)
            clear = np.isinf(near)
            seen[np.flatnonzero(seen)[~clear]] = False
        return seen


def footprint_outline(spacing: float = 0.05, inflate: float = 0.0, ahead: float = 0.0) -> np.ndarray:
    """Points (m) every ``spacing`` along the car's outline grown by ``inflate`` (and stretched
    ``ahead`` m beyond the front bumper), in the rear axle's frame (x forward, y left)."""
    front = car.CAR_LENGTH_M - car.CAR_REAR_OVERHANG_M + inflate + ahead
    rear = -car.CAR_REAR_OVERHANG_M - inflate
    half = car.CAR_WIDTH_M / 2.0 + inflate
    xs = np.linspace(rear, front, max(2, int(math.ceil((front - rear) / spacing)) + 1))
    ys = np.linspace(-half, half, max(2, int(math.ceil(2.0 * half / spacing)) + 1))
    return np.concatenate((np.column_stack((xs, np.full_like(xs, half))), np.column_stack((xs, np.full_like(xs, -half))),
                           np.column_stack((np.full_like(ys, front), ys)), np.column_stack((np.full_like(ys, rear), ys))))


def arc_poses(pose: tuple[float, float, float], steering: float, length: float, step: float = 0.05) -> np.ndarray:
    """Rear-axle poses (k, 3) along the kinematic arc from ``pose`` with ``steering`` (rad, left
    positive) over the signed path ``length`` (m; negative reverses), every ``step`` m, ``pose``
    excluded."""
    n = max(1, int(math.ceil(abs(length) / step)))
    s = np.linspace(length / n, length, n)
    k = math.tan(steering) / car.WHEELBASE_M
    x, y, yaw = pose
    if abs(k) < 1e-9:
        return np.column_stack((x + s * math.cos(yaw), y + s * math.sin(yaw), np.full(n, yaw)))
    th = yaw + k * s
    return np.column_stack((x + (np.sin(th) - math.sin(yaw)) / k, y - (np.cos(th) - math.cos(yaw)) / k, th))


def swept(poses: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """The outline placed at every pose, (k * m, 2)."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    ox, oy = outline[:, 0][None, :], outline[:, 1][None, :]
    return np.column_stack(((poses[:, 0:1] + c * ox - s * oy).ravel(), (poses[:, 1:2] + s * ox + c * oy).ravel()))
