"""The wire codec round-trips every hot-path message and rejects malformed bytes with a reason."""

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from schemas import (
    ControllerState, DecodeError, DriveCommand, FollowedWall, GroundTruth, LaserScan, MuxStatus,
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


# --- physical bounds (schemas.messages): what the codec accepts is what physics allows --------

from schemas import messages as msg  # noqa: E402
from schemas.codec import _SCAN, MAGIC  # noqa: E402


def raw_scan(n=11, stamp=1.0, a_min=-0.5, a_max=None, a_inc=0.1, t_inc=0.0, scan_time=0.025, r_min=0.06, r_max=10.0,
             ranges=None) -> bytes:
    """A scan payload packed field by field, bypassing the model's validation (as a peer could)."""
    ranges = np.full(n, 2.0, dtype="<f4") if ranges is None else np.asarray(ranges, dtype="<f4")
    a_max = a_min + (ranges.size - 1) * a_inc if a_max is None else a_max
    head = _SCAN.pack(stamp, 1, a_min, a_max, a_inc, t_inc, scan_time, r_min, r_max, ranges.size, 0)
    return struct.pack("<2sBB", MAGIC, SCHEMA_VERSION, 1) + head + struct.pack("<H", 5) + b"laser" + ranges.tobytes()


def raw_drive(stamp=1.0, speed=0.0, steer=0.0, accel=0.0, jerk=0.0, sav=0.0) -> bytes:
    return (struct.pack("<2sBB", MAGIC, SCHEMA_VERSION, 3) + struct.pack("<dQddddd", stamp, 1, speed, steer, accel, jerk, sav)
            + struct.pack("<H", 0))


@pytest.mark.parametrize("fields, words", [
    (dict(a_inc=5e-324), "angle_increment is 5e-324 rad, below the physical"),
    (dict(a_inc=-5e-5), "angle_increment is -5e-05 rad, below the physical"),
    (dict(a_min=1e308), "angle_min is 1e.308 rad, beyond"),
    (dict(a_min=-7.0), "angle_min is -7.0 rad, beyond"),
    (dict(a_min=0.0, a_max=7.0, a_inc=0.7), "angle_max is 7.0 rad, beyond"),
    (dict(n=1081, a_min=-6.0, a_max=6.0, a_inc=0.01), "1081 beams of 0.01 rad span 10.8 rad, more than one turn"),
    (dict(a_max=2.0), "angle_max 2.0 does not match angle_min"),
    (dict(r_min=5.0, r_max=1.0), r"range limits \[5.0, 1.0\] are invalid"),
    (dict(r_max=1e5), "range_max is 100000.0 m, beyond the physical"),
    (dict(r_max=float("inf")), "range_max is inf, must be finite"),
    (dict(scan_time=-1.0), "scan_time is -1.0 s"),
    (dict(t_inc=5.0), "time_increment is 5.0 s"),
    (dict(stamp=1e11), "stamp is 100000000000.0 s, beyond"),
    (dict(ranges=[1.0, 2.0, 3e38, -1e5, 4.0]), r"ranges\[2\] is 3.* m: a finite reading beyond 10000 m is not physical \(2 such\)"),
])
def test_a_scan_beyond_physics_is_refused_naming_the_field(fields, words):
    with pytest.raises(DecodeError, match=words):
        decode(raw_scan(**fields), LaserScan)


def test_the_model_refuses_what_the_codec_refuses():
    with pytest.raises(ValueError, match="below the physical"):
        make_scan(11, angle_increment=5e-324, angle_max=-2.356194)
    with pytest.raises(ValueError, match="not physical"):
        make_scan(5, angle_increment=0.1, angle_min=0.0, angle_max=0.4, ranges=np.array([1, 2, 3, 1e30, 5], np.float32))
    with pytest.raises(ValueError, match="does not match"):
        make_scan(100, angle_max=0.0)


@pytest.mark.parametrize("fields", [
    dict(),  # an ordinary scan
    dict(n=0),  # empty (safety decides what that means)
    dict(n=1, a_min=0.3, a_max=0.3),
    dict(a_inc=-0.1, a_min=0.5),  # clockwise
    dict(a_inc=msg.MIN_ANGLE_INCREMENT_RAD, a_min=0.0),  # the finest allowed
    dict(n=360, a_min=0.0, a_inc=2 * math.pi / 359),  # a full turn, last beam on the first
    dict(n=360, a_min=-math.pi, a_max=math.pi, a_inc=2 * math.pi / 360),  # a driver counting n for n - 1 steps
    dict(r_min=0.0, r_max=msg.MAX_RANGE_M, ranges=[0.0, -1.0, 1e4, -1e4, np.nan, np.inf, -np.inf, 9999.0]),
    dict(stamp=1.7e9),  # a Unix-time sensor clock
    dict(stamp=4294967295.0),  # a ROS 1 uint32 wrap, as real CARMEN logs carry
])
def test_odd_but_physical_scans_pass(fields):
    scan = decode(raw_scan(**fields), LaserScan)
    LaserScan(**{k: getattr(scan, k) for k in LaserScan.model_fields})  # and the model agrees


@pytest.mark.parametrize("fields, words", [
    (dict(speed=1e308), "speed is 1e.308 m/s, beyond the physical"),
    (dict(speed=-101.0), "speed is -101.0 m/s"),
    (dict(steer=-50.0), "steering_angle is -50.0 rad"),
    (dict(steer=1.6), "steering_angle is 1.6 rad"),
    (dict(accel=1e3), "acceleration is 1000.0"),
    (dict(jerk=1e9), "jerk is 1000000000.0"),
    (dict(sav=1e4), "steering_angle_velocity is 10000.0"),
    (dict(stamp=-1e300), "stamp is -1e.300 s"),
])
def test_a_drive_command_beyond_physics_is_refused_naming_the_field(fields, words):
    with pytest.raises(DecodeError, match=words):
        decode(raw_drive(**fields), DriveCommand)
    model = {"speed": "speed", "steer": "steering_angle", "accel": "acceleration", "jerk": "jerk",
             "sav": "steering_angle_velocity", "stamp": "stamp"}
    kw = {"stamp": 1.0, **{model[k]: v for k, v in fields.items()}}
    with pytest.raises(ValueError, match=words):
        DriveCommand(**kw)


def test_commands_beyond_the_cars_limits_but_physical_pass_for_the_mux_to_clamp():
    """25 m/s and 1.2 rad are far beyond the car (4 m/s, 0.34 rad) but physical: they must reach
    the mux, which clamps them and counts the clamp."""
    for speed, steer in ((25.0, 1.2), (-100.0, -math.pi / 2), (msg.MAX_DRIVE_SPEED_MPS, msg.MAX_DRIVE_STEERING_RAD)):
        back = decode(raw_drive(speed=speed, steer=steer), DriveCommand)
        assert (back.speed, back.steering_angle) == (speed, steer)
        assert DriveCommand(stamp=1.0, speed=speed, steering_angle=steer) == back.model_copy(update={"seq": 0})


def test_walls_stamps_are_bounded_like_the_scans_they_come_from():
    """The controller stamps its command with the walls' stamp: a walls message the codec accepts
    must give a command the codec accepts."""
    raw = bytearray(encode(Walls(stamp=3.0, seq=1)))
    struct.pack_into("<d", raw, 4, 1e300)
    with pytest.raises(DecodeError, match="stamp is 1e.300 s, beyond"):
        decode(bytes(raw), Walls)
    with pytest.raises(ValueError, match="beyond"):
        Walls(stamp=-1e300)


def _scene_walls(**extra) -> Walls:
    from schemas.messages import SceneEvent, WallScene

    segs = [WallSegment(x0=-1, y0=0.6, x1=3, y1=0.6, r=0.6, theta=math.pi / 2, n_points=80, residual=0.01),
            WallSegment(x0=3, y0=0.6, x1=3, y1=3.0, r=3.0, theta=0.0, n_points=40, residual=0.02)]
    left = WallScene(side="left", segment=0, corner=SceneEvent(kind="concave", x=3.0, y=0.6, other=1, scans=5, travelled=0.3,
                                                                confidence=1.0, confirmed=True),
                     end=SceneEvent(kind="doorway", x=2.5, y=0.6, other=-1, scans=2, travelled=0.05, confidence=0.5))
    right = WallScene(side="right", segment=1, end=SceneEvent(kind="convex", x=1.0, y=-1.0, scans=1))
    return Walls(stamp=3.0, seq=9, method="downsample", segments=segs, scene_left=left, scene_right=right, blind=True, **extra)


def _old_walls_payload(segments: list[WallSegment], scene: bytes = b"", scene_flags: int = 0) -> bytes:
    """A Walls payload as builds before the scene owned corners wrote it, by hand from the layout
    (header, stamp/seq/front/flags, frame_id, method, left wall, then Walls.corner and Walls.wall_end
    in flags bits 2 and 3, [scene], segments): not from our encoder."""
    flags = 0b1 | 0b100 | 0b1000 | scene_flags
    text = lambda t: struct.pack("<H", len(t)) + t
    body = [b"WF", bytes([SCHEMA_VERSION, 2]), struct.pack("<dQdB", 1.0, 2, math.inf, flags), text(b"laser"), text(b"downsample"),
            struct.pack("<ddi", 0.6, 0.0, 0),            # left wall
            struct.pack("<dddB", 3.0, 0.6, 1.57, 1),      # the old corner: x, y, angle, kind "right"
            struct.pack("<dd", 2.5, 0.6),                 # the old wall_end
            scene, struct.pack("<I", len(segments))]
    body += [struct.pack("<8d", s.x0, s.y0, s.x1, s.y1, s.r, s.theta, s.n_points, s.residual) for s in segments]
    return b"".join(body)


def test_walls_scene_round_trips_and_old_payloads_still_decode():
    walls = _scene_walls(left=FollowedWall(side="left", distance=0.6, angle=0.0, segment=0))
    back = decode(encode(walls), Walls)
    assert back.model_dump() == walls.model_dump()
    assert back.scene_left.corner.confirmed and not back.scene_left.end.confirmed and back.blind
    assert encode(walls)[4 + 24] & 0b1100 == 0  # the retired corner / wall_end bits are never written
    # a payload written before the scene existed (corner and wall_end, no scene) decodes: the old
    # fields are read past and dropped, everything else is kept
    old = decode(_old_walls_payload(walls.segments), Walls)
    assert old.left == walls.left and old.segments == walls.segments and old.scene_left is None and old.scene_right is None
    assert "corner" not in Walls.model_fields and "wall_end" not in Walls.model_fields
    # ... and one written with both the old fields and the scene after them
    scene = struct.pack("<iB", 0, 1) + struct.pack("<BddiIddB", 0, 3.0, 0.6, 1, 5, 0.3, 1.0, 1)
    both = decode(_old_walls_payload(walls.segments, scene, scene_flags=32), Walls)
    assert both.scene_left.corner.model_dump() == walls.scene_left.corner.model_dump() and both.scene_left.end is None
    with pytest.raises(DecodeError, match="wall_end: truncated"):
        decode(_old_walls_payload(walls.segments)[:4 + 25 + 7 + 12 + 20 + 25 + 10], Walls)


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


# --- pinned kind ids -------------------------------------------------------------------------

PINNED_KINDS = {
    "LaserScan": 1, "Walls": 2, "DriveCommand": 3,
    "SafetyStatus": 16, "GroundTruth": 17, "ControllerState": 18, "MuxStatus": 19, "ServiceHealth": 20, "ParamReply": 21, "Odometry": 22,
    "RecoveryState": 23,
    "LogLine": 24,
}
"""The kind byte of every message type as recordings hold it. Never edit a number here: a changed id
decodes old MCAP recordings as the wrong type (or refuses them). Add new types with new numbers."""


def test_kind_ids_are_the_pinned_table():
    from schemas.codec import KIND_IDS

    assert {model.__name__: kind for model, kind in KIND_IDS.items()} == PINNED_KINDS


@pytest.mark.parametrize("message", [
    make_scan(10),
    Walls(stamp=1.0, seq=1),
    DriveCommand(stamp=1.0, seq=1, source="autonomy", speed=0.0, steering_angle=0.0),
    SafetyStatus(stamp=1.0, stop=False),
    GroundTruth(stamp=1.0, pose=Pose(x=0, y=0, yaw=0)),
    ControllerState(stamp=1.0, mode="angle"),
    MuxStatus(stamp=1.0, winner="none"),
    ServiceHealth(service="mux", pid=1, wall_time=2.0, uptime=1.0),
    ParamReply(service="mux", ok=True),
], ids=lambda m: type(m).__name__)
def test_the_header_carries_the_pinned_kind(message):
    raw = encode(message)
    assert raw[:4] == b"WF" + bytes([SCHEMA_VERSION, PINNED_KINDS[type(message).__name__]])


def test_every_topic_message_has_a_pinned_kind():
    from schemas.codec import KIND_IDS
    from schemas.topics import TOPICS, health_topic, log_topic

    topics = (*TOPICS, health_topic("any"), log_topic("any"))
    missing = {t.name: t.message.__name__ for t in topics if t.message not in KIND_IDS}
    assert not missing, f"topics whose message has no pinned codec kind: {missing}"


@pytest.mark.parametrize("table, words", [
    (((LaserScan, 1), (Walls, 1)), "kind id 1 is both LaserScan and Walls"),
    (((LaserScan, 1), (LaserScan, 2)), "LaserScan has two kind ids"),
    (((LaserScan, 256),), "does not fit"),
    (((LaserScan, 0),), "does not fit"),
])
def test_a_clashing_kind_table_is_refused(table, words):
    from schemas.codec import _pin

    with pytest.raises(ValueError, match=words):
        _pin(table)


def test_trusted_builds_what_model_construct_builds():
    """The decoders' ``trusted``: with every field given, the same object as model_construct
    (values, fields set, no extra) without its cost; with some missing, model_construct itself
    (the defaults filled in)."""
    from schemas.messages import DriveCommand, WallSegment, trusted

    values = dict(x0=1.0, y0=2.0, x1=3.0, y1=4.0, r=1.0, theta=0.1, n_points=10, residual=0.01)
    fast, slow = trusted(WallSegment, **values), WallSegment.model_construct(**values)
    assert type(fast) is WallSegment and fast == slow
    assert fast.__pydantic_fields_set__ == slow.__pydantic_fields_set__ == set(values)
    assert fast.__pydantic_extra__ is None and fast.__pydantic_private__ is None
    assert fast.model_dump() == slow.model_dump() and fast.length() == slow.length()
    part = trusted(DriveCommand, stamp=1.0, seq=3, speed=0.5)
    assert part == DriveCommand.model_construct(stamp=1.0, seq=3, speed=0.5)
    assert part.steering_angle == 0.0 and part.__pydantic_fields_set__ == {"stamp", "seq", "speed"}
    cmd = DriveCommand(stamp=1.0, seq=3, source="autonomy", speed=0.5, steering_angle=0.1)
    back = decode(encode(cmd), DriveCommand)
    assert back == cmd and back.__pydantic_fields_set__ == set(DriveCommand.model_fields)
