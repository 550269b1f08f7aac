"""Safety core on synthetic UST-10LX scans: corridors, walls ahead, thin posts, the hold, TTC arcs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.messages import LaserScan
from schemas.params import ParamError, SafetyParams
from services.safety.bounded_box import box_length, share_in_box
from services.safety.core import SafetyCore
from services.safety.ttc import corridor_ttc

BEAMS = 1081
FOV = math.radians(270.0)
ANGLES = -FOV / 2 + np.arange(BEAMS) * FOV / (BEAMS - 1)


def scan(ranges: np.ndarray, stamp: float = 0.0) -> LaserScan:
    return LaserScan(
        stamp=stamp, angle_min=-FOV / 2, angle_max=FOV / 2, angle_increment=FOV / (BEAMS - 1),
        range_min=0.06, range_max=10.0, ranges=np.asarray(ranges, dtype=np.float32),
    )


def corridor(half: float = 0.6, front: float | None = None) -> np.ndarray:
    """Ranges in a corridor with walls at y = +-half and an optional wall across at x = front."""
    with np.errstate(divide="ignore"):
        r = np.where(np.abs(np.sin(ANGLES)) > 1e-9, half / np.abs(np.sin(ANGLES)), np.inf)
        if front is not None:
            c = np.cos(ANGLES)
            r = np.minimum(r, np.where(c > 1e-9, front / np.where(c > 1e-9, c, 1.0), np.inf))
    r[r > 10.0] = np.inf
    return r


def with_post(r: np.ndarray, x: float, y: float, radius: float) -> np.ndarray:
    """Add a round post (a chair leg) of ``radius`` centred at (x, y): exact ray-circle hits."""
    dx, dy = np.cos(ANGLES), np.sin(ANGLES)
    b = dx * x + dy * y
    disc = b * b - (x * x + y * y - radius * radius)
    hit = np.where((disc >= 0) & (b > 0), b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    return np.minimum(r, hit)


def test_corridor_side_walls_never_stop_at_any_speed() -> None:
    for method in ("box", "ttc", "box+ttc"):
        p = SafetyParams(method=method)
        for v in (0.0, 0.5, 1.0, 2.0, 3.0, 4.0):
            for steer in (-0.03, 0.0, 0.03):
                status = SafetyCore().update(scan(corridor(0.6)), v, p, steer)
                assert not status.stop, (method, v, steer, status.reason)


def test_full_lock_into_a_side_wall_is_a_stop_once_no_reachable_arc_clears_it() -> None:
    """The arcs the wheels can reach within the reaction time are what the car can drive: safety
    does not count on the law to straighten out. A wall 0.35 m to the right, full lock right: at
    0.5 m/s it is beyond the stopping distance; at 2 m/s no reachable arc clears it in time."""
    r = np.where(np.sin(ANGLES) < -1e-9, 0.35 / np.maximum(-np.sin(ANGLES), 1e-9), np.inf)
    r[r > 10.0] = np.inf
    p = SafetyParams(method="ttc")
    assert not SafetyCore().update(scan(r), 0.5, p, -0.34).stop
    status = SafetyCore().update(scan(r), 2.0, p, -0.34)
    assert status.stop and "ttc" in status.rule


def test_wall_ahead_inside_the_box_stops_with_a_reason() -> None:
    p = SafetyParams(method="box")
    status = SafetyCore().update(scan(corridor(0.6, front=0.5)), 1.0, p)
    assert status.stop and status.rule == "box"
    assert status.share_inside > p.threshold and "0.67 m ahead" in status.reason
    assert status.box_length == pytest.approx(box_length(p, 1.0)) and status.box_width == pytest.approx(0.28)


def test_box_lengths_of_both_rules() -> None:
    turn = SafetyParams(rule="turn", c=0.25)
    assert box_length(turn, 3.0) == pytest.approx(0.325 / math.tan(0.34) - 0.25)
    friction = SafetyParams(rule="friction", mu=0.2)
    assert box_length(friction, 2.0) == pytest.approx(4.0 / (2 * 0.2 * 9.81))
    assert box_length(friction, 0.0) == friction.min_length


def test_chair_leg_is_below_the_share_threshold_but_stops() -> None:
    r = with_post(corridor(0.6), 0.5, 0.0, 0.01)
    p = SafetyParams()
    share, count = share_in_box(scan(r), box_length(p, 1.0), 0.14)
    assert 0 < share < p.threshold  # the report's rule alone would drive into it
    with pytest.raises(ValueError, match="box_min_points"):  # the share rule alone is refused
        SafetyParams(method="box", box_min_points=0)
    status = SafetyCore().update(scan(r), 1.0, p)
    assert status.stop and "box" in status.rule and "ttc" in status.rule
    assert SafetyCore().update(scan(r), 1.0, SafetyParams(method="ttc")).stop


def test_ttc_looks_farther_ahead_at_speed() -> None:
    r = scan(with_post(corridor(0.6), 1.2, 0.0, 0.01))  # beyond the 0.67 m box
    p = SafetyParams(method="ttc", ttc_threshold=0.5)
    assert not SafetyCore().update(r, 1.0, p).stop  # 1.2 s away
    status = SafetyCore().update(r, 3.0, p)  # 0.4 s away
    assert status.stop and status.ttc_min == pytest.approx((1.2 - 0.01) / 3.0, abs=0.01)


def test_ttc_follows_the_steered_arc() -> None:
    r = scan(with_post(corridor(2.0), 0.6, 0.0, 0.05))  # a 10 cm post 0.6 m ahead
    p = SafetyParams(method="ttc")
    assert SafetyCore().update(r, 3.0, p, 0.0).stop  # no arc within reach clears it in time
    assert not SafetyCore().update(r, 3.0, p, 0.34).stop  # turning out of its way
    # A post on the arc itself is reached along the arc: TTC = arc length / v.
    kappa = math.tan(0.34) / 0.325
    R = 1.0 / kappa
    laser_r = math.hypot(0.275, R)
    start = math.atan2(-R, 0.275)
    a = start + 0.8 / laser_r  # 0.8 m along the laser's circle
    px, py = laser_r * math.cos(a) - 0.275, R + laser_r * math.sin(a)
    ttc = corridor_ttc(scan(with_post(np.full(BEAMS, np.inf), px, py, 0.02)), 2.0, 0.34, 0.14)
    assert ttc.min() == pytest.approx(0.4, abs=0.03)


def test_sparse_invalid_readings_are_not_obstacles_but_minus_inf_is() -> None:
    r = corridor(0.6)
    r[500:520] = np.nan  # REP 117: a few errors and zeros among real returns are not obstacles
    r[560:570] = 0.0
    assert not SafetyCore().update(scan(r), 2.0, SafetyParams()).stop
    assert np.isinf(corridor_ttc(scan(r), 2.0, 0.0, 0.14)[500:570]).all()
    r[600] = -np.inf  # too close to measure: an obstacle at range_min
    status = SafetyCore().update(scan(r), 2.0, SafetyParams())
    assert status.stop and "too_close" in status.rule and status.speed_limit == 0.0


def test_stop_is_held_until_clear_for_hold_time() -> None:
    p = SafetyParams(hold_time=0.5)
    core = SafetyCore()
    blocked, clear = corridor(0.6, front=0.4), corridor(0.6)
    assert core.update(scan(blocked, 0.0), 1.0, p).stop
    held = core.update(scan(clear, 0.3), 0.0, p)
    assert held.stop and held.reason.startswith("holding:")
    assert core.update(scan(blocked, 0.4), 0.0, p).stop  # fires again: the hold restarts
    assert core.update(scan(clear, 0.85), 0.0, p).stop
    released = core.update(scan(clear, 0.95), 0.0, p)
    assert not released.stop and released.reason == ""


def test_a_clock_that_goes_back_is_one_stale_stop_on_the_new_clock() -> None:
    p = SafetyParams(hold_time=0.5)
    core = SafetyCore()
    blocked, clear = corridor(0.6, front=0.4), corridor(0.6)
    assert core.update(scan(blocked, 30.0), 1.0, p).stop
    assert core.update(scan(clear, 30.2), 0.0, p).stop  # held on the old clock
    back = core.update(scan(clear, 0.0), 0.0, p)  # the clock restarted at t = 0 (a simulator reset)
    assert back.stop and "stale" in back.rule and "went back" in back.reason
    assert core.update(scan(clear, 0.3), 0.0, p).stop  # held 0.5 s on the new clock, not until t = 30.7
    assert not core.update(scan(clear, 0.55), 0.0, p).stop
    assert core.update(scan(blocked, 0.575), 1.0, p).stop  # an obstacle still stops at once


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ParamError, match="method"):
        SafetyParams().merged({"method": "magic"})
    with pytest.raises(ParamError, match="ttc_threshold"):
        SafetyParams().merged({"ttc_threshold": -1})


@settings(max_examples=150, deadline=None)
@given(
    x=st.floats(0.12, 0.6), y=st.floats(-0.12, 0.12), radius=st.floats(0.01, 0.1),
    speed=st.floats(0.0, 4.0), steering=st.floats(-0.34, 0.34),
    method=st.sampled_from(["box", "box+ttc"]), rule=st.sampled_from(["turn", "friction"]),
    half=st.floats(0.3, 3.0),
)
def test_any_obstacle_inside_the_box_stops(x, y, radius, speed, steering, method, rule, half) -> None:
    """A post at least 2 cm across lying wholly inside the box is a stop, at any speed and steering."""
    p = SafetyParams(method=method, rule=rule)
    length, hw = box_length(p, speed), p.width / 2 + p.margin
    if not (x - radius > 0.06 and x + radius <= length and abs(y) + radius <= hw):
        return  # not wholly inside this box
    status = SafetyCore().update(scan(with_post(corridor(half), x, y, radius)), speed, p, steering)
    assert status.stop, status


@settings(max_examples=100, deadline=None)
@given(half=st.floats(0.3, 3.0), speed=st.floats(0.0, 4.0), steering=st.floats(-0.05, 0.05))
def test_parallel_side_walls_alone_never_stop(half, speed, steering) -> None:
    """Walls the car is driving parallel to, at 0.3 m or more, are never in its way."""
    assert not SafetyCore().update(scan(corridor(half)), speed, SafetyParams(), steering).stop
