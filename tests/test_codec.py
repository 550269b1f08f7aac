"""The wire codec round-trips every hot-path message and rejects malformed bytes with a reason."""

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from schemas import (
    ControllerState, Corner, DecodeError, DriveCommand, FollowedWall, GroundTruth, LaserScan, MuxStatus,
    ParamReply, Pose, SafetyStatus, ServiceHealth, Walls, WallSegment, decode, encode,
)
from schemas.codec import SCHEMA_VERSION


def make_scan(n: int = 1081, **kw) -> LaserScan:
    rng = np.random.default_rng(0)
    base = dict(
        stamp=12.5, seq=7, frame_id="laser", angle_min=-2.356194, angle_max=2.356194,
        angle_increment=4.712389 / (n - 1), scan_time=0.025, range_min=0.06, range_max=10.0,
        ranges=rng.uniform(0.1, 9.0, n).astype(np.float32),
    )
    base.update(kw)
    return LaserScan(**base)


def test_scan_round_trip_keeps_every_field_and_rep117_values():
    scan = make_scan()
    scan.ranges[:3] = [np.inf, -np.inf, np.nan]
    back = decode(encode(scan), LaserScan)
    assert back.frame_id == scan.frame_id
    for field in ("stamp", "seq", "angle_min", "angle_max", "angle_increment", "range_min", "range_max", "scan_time"):
        assert getattr(back, field) == pytest.approx(getattr(scan, field), rel=1e-6), field
    np.testing.assert_array_equal(back.ranges, scan.ranges)
    assert back.ranges.dtype == np.float32
    assert np.isposinf(back.ranges[0]) and np.isneginf(back.ranges[1]) and np.isnan(back.ranges[2])
    # Beam angles are exact: angle_min and the increment travel as float64.
    assert back.angle_increment == scan.angle_increment


def test_scan_with_intensities_round_trips():
    scan = make_scan(100, intensities=np.arange(100, dtype=np.float32))
    np.testing.assert_array_equal(decode(encode(scan), LaserScan).intensities, scan.intensities)


def test_walls_and_drive_round_trip():
    walls = Walls(
        stamp=3.0, seq=9, method="downsample",
        segments=[WallSegment(x0=-1, y0=0.6, x1=3, y1=0.6, r=0.6, theta=math.pi / 2, n_points=80, residual=0.01)],
        left=FollowedWall(side="left", distance=0.6, angle=0.0, segment=0), front_distance=4.2,
    )
    back = decode(encode(walls), Walls)
    assert back.model_dump() == walls.model_dump()
    cmd = DriveCommand(stamp=3.0, seq=9, source="autonomy", speed=1.5, steering_angle=-0.2)
    assert decode(encode(cmd), DriveCommand) == cmd


@pytest.mark.parametrize("message", [
    SafetyStatus(stamp=1.0, stop=True, reason="box"),
    GroundTruth(stamp=1.0, pose=Pose(x=1, y=2, yaw=0.3)),
    ControllerState(stamp=1.0, mode="angle"),
    MuxStatus(stamp=1.0, winner="safety", live=["safety"]),
    ServiceHealth(service="mux", pid=1, wall_time=2.0, uptime=1.0),
    ParamReply(service="mux", ok=False, reason="no"),
])
def test_json_bodied_messages_round_trip(message):
    back = decode(encode(message), type(message))
    assert back.model_dump_json() == message.model_dump_json()  # JSON text: NaN fields compare equal


@pytest.mark.parametrize("payload, words", [
    (b"", "shorter than"),
    (b"XY\x01\x01rest", "bad magic"),
    (b"WF" + bytes([SCHEMA_VERSION + 1, 1]), "schema version"),
])
def test_header_errors_name_the_problem(payload, words):
    with pytest.raises(DecodeError, match=words):
        decode(payload, LaserScan)


def test_wrong_kind_is_refused():
    with pytest.raises(DecodeError, match="DriveCommand.*LaserScan was expected"):
        decode(encode(DriveCommand(stamp=0.0)), LaserScan)


def test_wrong_array_length_is_refused():
    raw = encode(make_scan())
    with pytest.raises(DecodeError, match="ranges: header says 1081"):
        decode(raw[:-4], LaserScan)
    with pytest.raises(DecodeError, match="ranges: header says 1081"):
        decode(raw + b"\x00\x00\x00\x00", LaserScan)


def test_nan_where_not_allowed_is_refused():
    raw = bytearray(encode(make_scan(10)))
    struct.pack_into("<d", raw, 4, math.nan)  # stamp
    with pytest.raises(DecodeError, match="stamp is nan"):
        decode(bytes(raw), LaserScan)
    cmd = bytearray(encode(DriveCommand(stamp=1.0, speed=1.0)))
    struct.pack_into("<d", cmd, 4 + 16, math.inf)  # speed
    with pytest.raises(DecodeError, match="must be finite"):
        decode(bytes(cmd), DriveCommand)


def test_zero_increment_and_bad_limits_are_refused():
    raw = bytearray(encode(make_scan(10)))
    struct.pack_into("<d", raw, 4 + 8 + 8 + 16, 0.0)  # angle_increment
    with pytest.raises(DecodeError, match="angle_increment is 0"):
        decode(bytes(raw), LaserScan)


def test_pydantic_models_refuse_bad_values_at_the_edge():
    with pytest.raises(ValueError):
        DriveCommand(stamp=math.nan)
    with pytest.raises(ValueError):
        make_scan(angle_increment=0.0)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600), st.sampled_from([LaserScan, Walls, DriveCommand, SafetyStatus, ServiceHealth]))
def test_random_bytes_never_crash_the_decoder(payload, kind):
    for raw in (payload, b"WF\x01" + payload[:1] + payload[1:]):
        try:
            decode(raw, kind)
        except DecodeError:
            pass


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=0, max_value=200), st.data())
def test_truncations_of_valid_payloads_are_refused(n, data):
    raw = encode(make_scan(max(n, 2)))
    cut = data.draw(st.integers(min_value=0, max_value=len(raw) - 1))
    with pytest.raises(DecodeError):
        decode(raw[:cut], LaserScan)


def _scene_walls(**extra) -> Walls:
    from schemas.messages import SceneEvent, WallScene

    segs = [WallSegment(x0=-1, y0=0.6, x1=3, y1=0.6, r=0.6, theta=math.pi / 2, n_points=80, residual=0.01),
            WallSegment(x0=3, y0=0.6, x1=3, y1=3.0, r=3.0, theta=0.0, n_points=40, residual=0.02)]
    left = WallScene(side="left", segment=0, corner=SceneEvent(kind="concave", x=3.0, y=0.6, other=1, scans=5, travelled=0.3,
                                                                confidence=1.0, confirmed=True),
                     end=SceneEvent(kind="doorway", x=2.5, y=0.6, other=-1, scans=2, travelled=0.05, confidence=0.5))
    right = WallScene(side="right", segment=1, end=SceneEvent(kind="convex", x=1.0, y=-1.0, scans=1))
    return Walls(stamp=3.0, seq=9, method="downsample", segments=segs, scene_left=left, scene_right=right, blind=True, **extra)


def test_walls_scene_round_trips_and_old_payloads_still_decode():
    walls = _scene_walls(left=FollowedWall(side="left", distance=0.6, angle=0.0, segment=0))
    back = decode(encode(walls), Walls)
    assert back.model_dump() == walls.model_dump()
    assert back.scene_left.corner.confirmed and not back.scene_left.end.confirmed and back.blind
    # a payload written before the scene existed (flags <= 0b11111, nothing after wall_end) decodes, without a scene
    old = Walls(stamp=1.0, seq=2, segments=walls.segments, left=walls.left, corner=Corner(x=3.0, y=0.6, angle=1.57, kind="right"))
    raw = encode(old)
    assert raw[4 + 24] <= 0b11111  # the flags byte after the magic/version/kind header and stamp, seq, front
    assert decode(raw, Walls).model_dump() == old.model_dump() and decode(raw, Walls).scene_left is None


def test_walls_scene_naming_a_missing_segment_or_kind_is_refused():
    from schemas.codec import DecodeError

    walls = _scene_walls()
    bad = walls.model_copy(update={"scene_right": walls.scene_right.model_copy(update={"segment": 7})})
    with pytest.raises(DecodeError, match="right scene names segment 7"):
        decode(encode(bad), Walls)
    raw = bytearray(encode(walls))
    i = raw.index(bytes([0]) + struct.pack("<d", 3.0))  # the left corner event: kind 0 then x = 3.0
    raw[i] = 9
    with pytest.raises(DecodeError, match="kind 9 is unknown"):
        decode(bytes(raw), Walls)
