"""Perception methods on synthetic scans of known walls, robustness to any scan, and the Walls contract."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import test_perception_scenes as ps
from schemas.codec import decode, encode
from schemas.messages import LaserScan, Walls, WallSegment
from schemas.params import ParamError, PerceptionParams
from services.perception.core import METHODS, RUNS, extract_walls

ALL = sorted(RUNS)
# Regression's windows hide a corner that falls inside one (its known weakness, the reason the
# report moved on); with finer windows it finds corners too.
CORNER_OVERRIDES = {"regression": {"regression_window": 0.08}}


def params(method: str, **extra) -> PerceptionParams:
    return PerceptionParams(method=method, **{**CORNER_OVERRIDES.get(method, {}), **extra})


def on_walls(x: float, y: float, walls, tol: float) -> bool:
    for x0, y0, x1, y1 in walls:
        dx, dy = x1 - x0, y1 - y0
        t = min(1.0, max(0.0, ((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy)))
        if math.hypot(x0 + t * dx - x, y0 + t * dy - y) <= tol:
            return True
    return False


def test_every_method_is_selectable_and_the_default_is_downsample() -> None:
    assert PerceptionParams().method == "downsample"
    assert set(ALL) == {"downsample", "regression", "hough", "recursion", "split_merge", "ransac"}
    assert set(METHODS) == set(RUNS)
    with pytest.raises(ParamError, match="method"):
        PerceptionParams().merged({"method": "kmeans"})
    with pytest.raises(ParamError, match="hough_n"):
        PerceptionParams().merged({"hough_n": 0})


@pytest.mark.parametrize("method", ALL)
def test_straight_wall(method: str) -> None:
    w = extract_walls(ps.scan(ps.STRAIGHT), params(method))
    assert w.method == method
    assert w.left is not None and w.right is None
    assert w.left.distance == pytest.approx(1.0, abs=0.01)
    assert abs(w.left.angle) < math.radians(1.0)
    seg = w.segments[w.left.segment]
    assert seg.length() > 4.0 and seg.residual < 0.01  # grazing beams far ahead thin out past max_gap
    assert w.front_distance == math.inf and w.scene_left.corner is None and w.scene_left.end is None


@pytest.mark.parametrize("noise", [0.01, 0.03])
@pytest.mark.parametrize("method", ALL)
def test_corridor_with_noise(method: str, noise: float) -> None:
    w = extract_walls(ps.scan(ps.CORRIDOR, noise=noise, seed=3), params(method))
    assert w.left is not None and w.right is not None
    assert w.left.distance == pytest.approx(1.0, abs=0.02 + noise)
    assert w.right.distance == pytest.approx(1.5, abs=0.02 + noise)
    assert abs(w.left.angle) < math.radians(3.0) and abs(w.right.angle) < math.radians(3.0)
    for s in w.segments:  # every segment lies on a true wall: no false walls
        assert on_walls(s.x0, s.y0, ps.CORRIDOR, 0.1) and on_walls(s.x1, s.y1, ps.CORRIDOR, 0.1), s


@pytest.mark.parametrize("method", ALL)
def test_angle_sign_follows_the_contract(method: str) -> None:
    """Car nose turned 10 deg left of a left wall's direction: the wall appears rotated clockwise."""
    yaw = math.radians(10.0)
    c, s = math.cos(-yaw), math.sin(-yaw)
    walls = [(c * x0 - s * y0, s * x0 + c * y0, c * x1 - s * y1, s * x1 + c * y1) for x0, y0, x1, y1 in ps.STRAIGHT]
    w = extract_walls(ps.scan(walls, noise=0.01), params(method))
    assert w.left is not None
    assert w.left.angle == pytest.approx(-yaw, abs=math.radians(1.0))
    assert w.left.distance == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize("angle", [90.0, 60.0, 120.0])
@pytest.mark.parametrize("method", ALL)
def test_corner_ahead(method: str, angle: float) -> None:
    """The wall scene finds a right, acute or obtuse corner ahead (seen once: not yet confirmed)."""
    walls = ps.corner_at(angle)
    w = extract_walls(ps.scan(walls, noise=0.01, seed=1), params(method))
    assert w.left is not None and w.left.distance == pytest.approx(1.0, abs=0.03)
    corner = w.scene_left.corner
    assert corner is not None and corner.kind == "concave", w.segments
    assert (corner.x, corner.y) == (pytest.approx(3.0, abs=0.1), pytest.approx(1.0, abs=0.1))
    assert not corner.confirmed and corner.scans == 1
    assert w.scene_left.end is None or w.scene_left.end.kind != "convex"  # the wall does not end at a concave corner
    expected_front = 3.0 if angle == 90.0 else None
    if expected_front:
        assert w.front_distance == pytest.approx(expected_front, abs=0.05)


@pytest.mark.parametrize("method", ALL)
def test_doorway_ends_the_side_wall(method: str) -> None:
    w = extract_walls(ps.scan(ps.DOORWAY, noise=0.01, seed=2), params(method))
    assert w.left is not None and w.left.distance == pytest.approx(1.0, abs=0.02)
    end = w.scene_left.end
    assert end is not None and end.kind == "doorway"
    assert (end.x, end.y) == (pytest.approx(1.0, abs=0.1), pytest.approx(1.0, abs=0.05))
    assert w.scene_left.corner is None


@pytest.mark.parametrize("method", ALL)
def test_convex_corner_ends_the_side_wall(method: str) -> None:
    w = extract_walls(ps.scan(ps.CONVEX, noise=0.01, seed=2), params(method))
    end = w.scene_left.end
    assert end is not None and end.kind == "convex"
    assert (end.x, end.y) == (pytest.approx(2.0, abs=0.1), pytest.approx(1.0, abs=0.05))


@pytest.mark.parametrize("method", ALL)
def test_wall_end_on_the_right_side(method: str) -> None:
    mirrored = [(x0, -y0, x1, -y1) for x0, y0, x1, y1 in ps.DOORWAY]
    w = extract_walls(ps.scan(mirrored, noise=0.01, seed=2), params(method))
    assert w.right is not None and w.left is None
    end = w.scene_right.end
    assert end is not None and end.kind == "doorway" and end.y == pytest.approx(-1.0, abs=0.05)
    assert end.x == pytest.approx(1.0, abs=0.1)


@pytest.mark.parametrize("method", ALL)
def test_a_wall_that_goes_on_has_no_end(method: str) -> None:
    w = extract_walls(ps.scan(ps.CORRIDOR, noise=0.01), params(method))
    for scene in (w.scene_left, w.scene_right):
        assert scene is not None and scene.end is None and scene.corner is None


@pytest.mark.parametrize("method", ALL)
def test_missing_beams(method: str) -> None:
    w = extract_walls(ps.scan(ps.CORRIDOR, noise=0.02, dropout=0.3, seed=5), params(method))
    assert w.left is not None and w.right is not None
    assert w.left.distance == pytest.approx(1.0, abs=0.05)
    assert w.right.distance == pytest.approx(1.5, abs=0.05)


@pytest.mark.parametrize("method", ALL)
def test_invalid_readings_are_ignored(method: str) -> None:
    """Every other beam garbage (NaN, +-inf, 0, below range_min, negative): same walls as without it."""
    clean = ps.scan(ps.CORRIDOR, noise=0.01, seed=4)
    garbage = np.array([np.nan, np.inf, -np.inf, 0.0, 0.01, -1.0], dtype=np.float32)
    dirty_ranges = clean.ranges.copy()
    dirty_ranges[1::2] = np.resize(garbage, dirty_ranges[1::2].size)
    dirty = clean.model_copy(update={"ranges": dirty_ranges})
    w = extract_walls(dirty, params(method))
    assert w.left is not None and w.left.distance == pytest.approx(1.0, abs=0.03)
    assert w.right is not None and w.right.distance == pytest.approx(1.5, abs=0.03)


@pytest.mark.parametrize("profile", [(100, 4.71), (180, math.pi), (541, math.radians(270)), (768, math.radians(269.6)), (1081, math.radians(270))])
@pytest.mark.parametrize("method", ALL)
def test_any_beam_count_and_field_of_view(method: str, profile: tuple[int, float]) -> None:
    beams, fov = profile
    # downsample_n counts beams: on a coarse scan the same spacing in angle is a smaller n.
    n = max(1, round(12 * (beams / fov) / (1081 / math.radians(270))))
    w = extract_walls(ps.scan(ps.CORRIDOR, beams=beams, fov=fov, noise=0.01, seed=6), params(method, downsample_n=n))
    assert w.left is not None and w.left.distance == pytest.approx(1.0, abs=0.05)
    assert w.right is not None and w.right.distance == pytest.approx(1.5, abs=0.05)


@pytest.mark.parametrize("method", ALL)
def test_clockwise_scan_gives_the_same_walls(method: str) -> None:
    ccw = ps.scan(ps.DOORWAY, noise=0.01, seed=2)
    cw = ccw.model_copy(update={"angle_min": ccw.angle_max, "angle_max": ccw.angle_min,
                                "angle_increment": -ccw.angle_increment, "ranges": ccw.ranges[::-1].copy()})
    a, b = extract_walls(ccw, params(method)), extract_walls(cw, params(method))
    assert b.left is not None and b.left.distance == pytest.approx(a.left.distance, abs=1e-6)
    assert b.scene_left.end is not None and b.scene_left.end.x == pytest.approx(a.scene_left.end.x, abs=1e-6)


@pytest.mark.parametrize("method", ALL)
def test_mostly_invalid_scan_gives_partial_walls(method: str) -> None:
    s = ps.scan(ps.CORRIDOR, noise=0.01)
    r = s.ranges.copy()
    r[: int(r.size * 0.6)] = np.nan  # the right half and the front are gone
    w = extract_walls(s.model_copy(update={"ranges": r}), params(method))
    assert w.right is None
    assert w.left is not None and w.left.distance == pytest.approx(1.0, abs=0.03)
    r[:] = np.inf
    empty = extract_walls(s.model_copy(update={"ranges": r}), params(method))
    assert empty.segments == [] and empty.left is None and empty.right is None and empty.front_distance == math.inf


@pytest.mark.parametrize("method", ALL)
def test_walls_are_valid_messages(method: str) -> None:
    """Walls are built without validation for speed: they must still be exactly what validation gives,
    and survive the wire codec."""
    w = extract_walls(ps.scan(ps.corner_at(90.0), noise=0.01), params(method))
    assert Walls.model_validate(w.model_dump()) == w
    assert decode(encode(w), Walls) == w
    segs = METHODS[method](*_points(ps.scan(ps.STRAIGHT)), params(method))
    assert segs and all(isinstance(s, WallSegment) for s in segs)
    for s in w.segments:
        assert s.r >= 0 and s.n_points >= 2 and s.residual >= 0
        # Hesse form and endpoints agree: both endpoints lie on the line
        for x, y in ((s.x0, s.y0), (s.x1, s.y1)):
            assert x * math.cos(s.theta) + y * math.sin(s.theta) == pytest.approx(s.r, abs=1e-6)


def _points(scan: LaserScan):
    from services.perception.geometry import scan_points

    return scan_points(scan, 8.0)


def test_max_range_limits_what_is_seen() -> None:
    w = extract_walls(ps.scan(ps.CORRIDOR), PerceptionParams(max_range=1.2))
    assert w.left is not None and w.right is None


float_ranges = st.one_of(
    st.floats(min_value=-5, max_value=40, width=32),
    st.sampled_from([0.0, float("nan"), float("inf"), float("-inf"), 0.001]),
)


@st.composite
def any_scan(draw) -> LaserScan:
    # any geometry within the physical bounds (schemas.messages): at most one turn, within +-2 pi
    increment = draw(st.floats(min_value=1e-4, max_value=0.1)) * draw(st.sampled_from([1.0, -1.0]))
    n = draw(st.integers(min_value=1, max_value=min(1200, int(2 * math.pi / abs(increment)) + 1)))
    span = (n - 1) * increment
    angle_min = draw(st.floats(min_value=max(-2 * math.pi, -2 * math.pi - span), max_value=min(2 * math.pi, 2 * math.pi - span)))
    kind = draw(st.sampled_from(["random", "walls", "constant"]))
    if kind == "random":
        ranges = np.array(draw(st.lists(float_ranges, min_size=n, max_size=n)), dtype=np.float32)
    elif kind == "constant":
        ranges = np.full(n, draw(float_ranges), dtype=np.float32)
    else:
        angles = angle_min + np.arange(n) * increment
        ranges = ps.cast(ps.CORRIDOR + ps.corner_at(90.0), angles, 10.0).astype(np.float32)
        bad = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
        ranges[bad] = np.nan
    return LaserScan(stamp=0.0, angle_min=angle_min, angle_max=angle_min + (n - 1) * increment, angle_increment=increment,
                     range_min=draw(st.sampled_from([0.0, 0.02, 0.06])), range_max=draw(st.sampled_from([5.0, 10.0, 30.0])), ranges=ranges)


@st.composite
def any_params(draw) -> PerceptionParams:
    return PerceptionParams(
        method=draw(st.sampled_from(ALL)), downsample_n=draw(st.integers(1, 200)), hough_n=draw(st.integers(1, 100)),
        split_min_points=draw(st.integers(2, 500)), ransac_hypotheses=draw(st.integers(4, 64)),
        max_gap=draw(st.floats(0.05, 5.0)), merge_angle=draw(st.floats(0.0, 1.0)), regression_window=draw(st.floats(0.02, 1.6)),
        hough_theta_res=draw(st.floats(0.005, 0.35)), hough_r_res=draw(st.floats(0.005, 1.0)),
    )


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scan=any_scan(), p=any_params())
def test_no_scan_of_any_shape_raises(scan: LaserScan, p: PerceptionParams) -> None:
    w = extract_walls(scan, p)
    assert isinstance(w, Walls) and w.method == p.method
    for s in w.segments:
        assert all(math.isfinite(v) for v in (s.x0, s.y0, s.x1, s.y1, s.r, s.theta, s.residual))
    for side in (w.left, w.right):
        if side is not None:
            assert 0 <= side.segment < len(w.segments) and math.isfinite(side.distance)
            assert -math.pi / 2 < side.angle <= math.pi / 2
    assert w.front_distance > 0
    decode(encode(w), Walls)
