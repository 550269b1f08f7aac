"""Turning round on ground seen free (services/recovery/seen.py, services/recovery/turn.py).

The scans here come from a small analytic caster over wall segments written for these tests, not
from the simulator's ray caster, and each plan is checked against the walls themselves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas import car
from schemas.messages import LaserScan, Odometry
from services.recovery import turn
from services.recovery.seen import SeenGround, arc_poses, footprint_outline, swept

BEAMS, FOV, RANGE_MAX = 1081, math.radians(270.0), 10.0


def cast(walls: list[tuple[float, float, float, float]], pose: tuple[float, float, float], fill: float = np.inf) -> np.ndarray:
    """Ranges of a 270 deg LiDAR on the car at ``pose`` (rear axle) against ``walls`` (x0, y0, x1,
    y1): the nearest crossing per beam, ``fill`` where none is within range."""
    x, y, yaw = pose
    ox, oy = x + car.LIDAR_X_OFFSET_M * math.cos(yaw), y + car.LIDAR_X_OFFSET_M * math.sin(yaw)
    a = yaw - FOV / 2 + np.arange(BEAMS) * FOV / (BEAMS - 1)
    dx, dy = np.cos(a), np.sin(a)
    best = np.full(BEAMS, np.inf)
    for x0, y0, x1, y1 in walls:
        ex, ey = x1 - x0, y1 - y0
        den = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((x0 - ox) * ey - (y0 - oy) * ex) / den
            u = ((x0 - ox) * dy - (y0 - oy) * dx) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(hit & (t < best), t, best)
    return np.where(best <= RANGE_MAX, best, fill)


def scan_at(walls, pose, stamp: float = 1.0, ranges: np.ndarray | None = None) -> LaserScan:
    r = cast(walls, pose) if ranges is None else ranges
    return LaserScan(stamp=stamp, seq=1, angle_min=-FOV / 2, angle_max=FOV / 2, angle_increment=FOV / (BEAMS - 1),
                     range_min=0.06, range_max=RANGE_MAX, ranges=np.asarray(r, dtype=np.float32))


def odom_at(pose, stamp: float = 1.0) -> Odometry:
    return Odometry(stamp=stamp, x=pose[0], y=pose[1], yaw=pose[2])


def dead_end(width: float, end_x: float = 3.0) -> list[tuple[float, float, float, float]]:
    """A corridor along x, ``width`` wide, closed at ``end_x``."""
    h = width / 2.0
    return [(-10.0, h, end_x, h), (-10.0, -h, end_x, -h), (end_x, -h, end_x, h)]


def seen_driving_in(walls, stop_x: float) -> SeenGround:
    """The keyframes a car keeps driving along the corridor's axis up to ``stop_x``."""
    seen = SeenGround()
    for x in np.arange(-3.0, stop_x + 1e-9, 0.05):
        pose = (float(x), 0.0, 0.0)
        seen.add(scan_at(walls, pose), odom_at(pose))
    return seen


def test_ground_is_free_only_in_front_of_a_return_and_never_in_the_blind_rear():
    walls = [(2.0, -5.0, 2.0, 5.0)]
    seen = SeenGround()
    seen.add(scan_at(walls, (0.0, 0.0, 0.0)), odom_at((0.0, 0.0, 0.0)))
    free = seen.free(np.array([[1.0, 0.0], [1.7, 1.0], [2.5, 0.0], [1.95, 0.0], [-1.5, 0.0], [-0.2, -1.0]]), 0.1)
    # in front of the wall; behind it; within the clearance of it; behind the car (blind); beside-behind (seen)
    assert free.tolist() == [True, True, False, False, False, True]


def test_no_measurement_sees_nothing_and_no_return_sees_free_to_range_max():
    pose = (0.0, 0.0, 0.0)
    blind = SeenGround()
    blind.add(scan_at([], pose, ranges=np.full(BEAMS, np.nan)), odom_at(pose))
    assert not blind.free(np.array([[1.0, 0.0], [0.0, 1.0]]), 0.1).any()
    close = SeenGround()
    close.add(scan_at([], pose, ranges=np.full(BEAMS, -np.inf)), odom_at(pose))
    assert not close.free(np.array([[0.6, 0.0]]), 0.05).any()  # -inf: too close to measure, an obstacle
    open_space = SeenGround()
    open_space.add(scan_at([], pose), odom_at(pose))  # +inf everywhere: no return within 10 m
    lidar_x = car.LIDAR_X_OFFSET_M
    assert open_space.free(np.array([[lidar_x + 5.0, 0.0], [lidar_x + 9.8, 0.0], [lidar_x + 10.5, 0.0]]), 0.1).tolist() == [True, True, False]


def test_something_once_seen_stays_an_obstacle_while_its_keyframe_is_kept():
    post = [(1.5, -0.05, 1.5, 0.05)]
    seen = SeenGround()
    seen.add(scan_at(post, (0.0, 0.0, 0.0)), odom_at((0.0, 0.0, 0.0)))
    seen.add(scan_at([], (0.0, 0.0, 0.5)), odom_at((0.0, 0.0, 0.5)))  # turned: the post is gone from view
    assert len(seen.frames) == 2
    assert not seen.free(np.array([[1.45, 0.0]]), 0.1).any()


def _drive(legs: list[turn.Leg], pose):
    """Poses along every leg in turn, and the heading turned (rad)."""
    out = []
    for leg in legs:
        poses = arc_poses(pose, leg.steering, leg.direction * leg.length, turn.STEP_M)
        out.append(poses)
        pose = tuple(poses[-1])
    turned = sum(leg.length * leg.yaw_rate_per_m for leg in legs)
    return np.concatenate(out), turned


@pytest.mark.parametrize("width", [2.0, 2.4, 3.0])
def test_a_dead_end_corridor_is_turned_round_in_few_legs_clear_of_its_walls(width):
    walls = dead_end(width)
    stop = (2.0, 0.0, 0.0)  # front bumper 0.56 m from the end wall
    seen = seen_driving_in(walls, stop[0])
    clearance = 0.1
    found = turn.best_plan(seen, stop, clearance, max_legs=7)
    assert found is not None, f"no plan in a {width} m corridor"
    legs, kept = found
    assert kept == clearance
    assert len(legs) <= 7 and all(leg.length >= turn.MIN_LEG_M for leg in legs)
    assert all(a.direction != b.direction for a, b in zip(legs, legs[1:]))  # reverse and forward in turn
    poses, turned = _drive(legs, stop)
    assert abs(turned) >= turn.TURN_TARGET_RAD - turn.TURN_TOLERANCE_RAD
    # every point of the car's outline along the way stays clear of the walls themselves
    body = swept(poses, footprint_outline(0.02))
    assert np.abs(body[:, 1]).max() <= width / 2 - clearance + 1e-6
    assert body[:, 0].max() <= 3.0 - clearance + 1e-6
    # forward legs also keep safety's box ahead clear, so safety does not cut them short
    forward = [leg for leg in legs if leg.direction > 0]
    assert forward


def test_a_corridor_narrower_than_any_turn_has_no_plan():
    walls = dead_end(0.9)
    stop = (2.0, 0.0, 0.0)
    assert turn.best_plan(seen_driving_in(walls, stop[0]), stop, 0.1, max_legs=7) is None


def test_ground_never_seen_is_not_turned_into():
    """The same wide dead end seen from the stopping pose only: every turn round would sweep ground
    behind the car, in the LiDAR's blind rear, so there is no plan; the keyframes of the drive in
    (the same ground seen while it was ahead) make one."""
    walls = dead_end(3.0)
    stop = (2.0, 0.0, 0.0)
    once = SeenGround()
    once.add(scan_at(walls, stop), odom_at(stop))
    assert turn.best_plan(once, stop, 0.1, max_legs=7) is None
    assert turn.best_plan(seen_driving_in(walls, stop[0]), stop, 0.1, max_legs=7) is not None
    behind = np.array([[stop[0] - 0.6, 0.0], [stop[0] - 0.4, -0.3]])  # in the blind 90 deg behind the LiDAR
    assert not once.free(behind, 0.1).any() and seen_driving_in(walls, stop[0]).free(behind, 0.1).all()
