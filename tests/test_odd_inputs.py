"""Odd but valid inputs: whatever the codec accepts, every perception method and the safety core
answer without raising, and what they cost does not grow with the magnitude of the values.

The scans are packed field by field (as any peer could send them) from the extremes the physical
bounds of ``schemas.messages`` allow: increments down to 1e-4 rad, full turns, clockwise sweeps,
angles at +-2 pi, readings of +-1e4 m, denormals, zeros, negatives, REP 117 codes, empty scans.
"""

from __future__ import annotations

import math
import struct
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas import messages as msg
from schemas.codec import _SCAN, MAGIC, SCHEMA_VERSION, DecodeError, decode, encode
from schemas.messages import LaserScan, SafetyStatus, Walls
from schemas.params import PerceptionParams, SafetyParams
from services.perception.core import RUNS, extract_walls
from services.safety.core import SafetyCore

TWO_PI = 2 * math.pi
ODD_READINGS = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-45, -1.0, 1e-3, 0.06, 0.5, 2.0, 29.99, 30.0, 30.01,
                9999.99, 1e4, -1e4]


def pack_scan(stamp, a_min, a_max, a_inc, t_inc, scan_time, r_min, r_max, ranges: np.ndarray) -> bytes:
    head = _SCAN.pack(stamp, 1, a_min, a_max, a_inc, t_inc, scan_time, r_min, r_max, ranges.size, 0)
    return struct.pack("<2sBB", MAGIC, SCHEMA_VERSION, 1) + head + struct.pack("<H", 5) + b"laser" + ranges.astype("<f4").tobytes()


@st.composite
def odd_payloads(draw) -> bytes:
    sign = draw(st.sampled_from([1.0, -1.0]))
    inc = sign * draw(st.one_of(
        st.sampled_from([5e-324, msg.MIN_ANGLE_INCREMENT_RAD, 1.0001e-4, math.radians(0.25), math.radians(1.0), 0.5, math.pi, TWO_PI]),
        st.floats(min_value=msg.MIN_ANGLE_INCREMENT_RAD, max_value=TWO_PI)))
    n = draw(st.integers(min_value=0, max_value=int(min(4000.0, TWO_PI / abs(inc) + 1))))
    span = max(n - 1, 0) * inc
    lo, hi = max(-TWO_PI, -TWO_PI - span), min(TWO_PI, TWO_PI - span)
    a_min = draw(st.one_of(st.sampled_from([lo, hi, 0.0]), st.floats(min_value=lo, max_value=hi)))
    a_max = a_min + span + draw(st.sampled_from([0.0, 0.0, 0.0, 1.0, -1.0, 1.9])) * inc
    a_max = min(max(a_max, -TWO_PI), TWO_PI)
    r_min = draw(st.sampled_from([0.0, 1e-45, 0.02, 0.06, 5.0]))
    r_max = draw(st.sampled_from([r_min + 1e-3, 1.0, 10.0, 30.0, 81.9, msg.MAX_RANGE_M]))
    fill = draw(st.one_of(st.sampled_from(ODD_READINGS), st.floats(min_value=-1e4, max_value=1e4, width=32)))
    ranges = np.full(n, fill, dtype=np.float32)
    if n:
        kind = draw(st.sampled_from(["sparse", "random", "wall"]))
        if kind == "random":
            ranges = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).choice(np.array(ODD_READINGS, np.float32), n)
        elif kind == "wall":  # a straight wall 1 m to the left, seen by whatever beams point at it
            ang = a_min + np.arange(n) * inc
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                ranges = np.where(np.sin(ang) > 0.05, 1.0 / np.sin(ang), np.inf).astype(np.float32)
        for i, v in draw(st.lists(st.tuples(st.integers(0, n - 1), st.sampled_from(ODD_READINGS)), max_size=40)):
            ranges[i] = v
    stamp = draw(st.sampled_from([0.0, 1e-300, 12.5, 1.7e9, 2.0**32 - 1.0, msg.MAX_STAMP_S * 0.999, -1.0]))
    scan_time = draw(st.sampled_from([0.0, 0.025, msg.MAX_SCAN_TIME_S]))
    t_inc = draw(st.sampled_from([0.0, 1.7e-5, -1.7e-5, 1.0]))
    return pack_scan(stamp, a_min, a_max, inc, t_inc, scan_time, r_min, r_max, ranges)


seen = {"accepted": 0, "refused": 0}


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(payload=odd_payloads(), speed=st.one_of(st.sampled_from([0.0, 4.0, -4.0, 100.0, -100.0]), st.floats(-100.0, 100.0)),
       steering=st.floats(-math.pi / 2, math.pi / 2), method=st.sampled_from(["box", "ttc", "box+ttc"]),
       rule=st.sampled_from(["turn", "friction"]))
def test_every_scan_the_codec_accepts_goes_through_every_core(payload, speed, steering, method, rule):
    try:
        scan = decode(payload, LaserScan)
    except DecodeError as exc:
        seen["refused"] += 1
        assert str(exc), "a refusal must say why"
        return
    seen["accepted"] += 1
    for name in RUNS:
        walls = extract_walls(scan, PerceptionParams(method=name))
        assert isinstance(walls, Walls)
        decode(encode(walls), Walls)  # and what comes out is itself valid on the wire
    status = SafetyCore().update(scan, speed, SafetyParams(method=method, rule=rule), steering)
    assert isinstance(status, SafetyStatus)
    decode(encode(status), SafetyStatus)


def test_most_odd_scans_were_accepted_so_the_cores_were_exercised():
    """Runs after the hypothesis test above (file order): the strategy must mostly build scans
    the codec accepts (about 80 %; at least 200 of the 400), else that test would prove nothing."""
    if seen["accepted"] + seen["refused"] == 0:
        pytest.skip("run with the hypothesis test above")
    assert seen["accepted"] >= 200 and seen["accepted"] >= 0.6 * (seen["accepted"] + seen["refused"]), seen


def _peak_bytes(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("method", sorted(RUNS))
def test_perception_memory_does_not_grow_with_the_readings_magnitude(method):
    """The same wall scaled from 1 m to 1e4 m away (range_max 1e4 m): the work is bounded by the
    beam count and the parameters (max_range), never by how far the readings say things are."""
    n, inc = 1081, math.radians(0.25)
    ang = -2.356194 + np.arange(n) * inc

    def run(scale: float):
        with np.errstate(divide="ignore"):
            ranges = np.where(np.sin(ang) > 0.05, scale / np.sin(ang), np.inf)
        ranges = np.where(ranges > msg.MAX_RANGE_M, np.inf, ranges).astype(np.float32)
        scan = decode(pack_scan(1.0, ang[0], ang[-1], inc, 0.0, 0.025, 0.0, msg.MAX_RANGE_M, ranges), LaserScan)
        return _peak_bytes(lambda: extract_walls(scan, PerceptionParams(method=method)))

    near = run(1.0)
    for scale in (10.0, 1e3, 1e4 * 0.999):
        assert run(scale) <= 2 * near + 65536, f"{method}: peak memory grows with the range {scale} m"
