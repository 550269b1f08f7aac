"""Car bridge: ROS 2 formats (keys, CDR, attachment) and a stand-in ROS 2 car for both backends.

The stand-in car is a separate zenoh session (a router, as rmw_zenohd or zenoh-bridge-ros2dds run
on a car) that speaks only the ROS formats: CDR made by rosbags, the exact keys and attachment.
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time

import numpy as np
import pytest
import zenoh

from schemas.messages import DriveCommand
from schemas.params import CarBridgeParams, ParamError
from schemas.topics import DRIVE_OUT, ODOM, SCAN
from car_bridge import attachment, keys, ros_msgs
from car_bridge.gate import CommandWatchdog
from services.runtime.client import StackClient
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import free_port, wait_for

ISSUE_HASHES = {
    "sensor_msgs/msg/LaserScan": "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    "ackermann_msgs/msg/AckermannDriveStamped": "RIHS01_48ca7612a08d3bb72744fd98b71b7cf2ea24c6ad50fa4e1aa0bbad963c90d8cf",
    # from an rmw_zenoh key another project recorded: "0/robot1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc9..."
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}
"""Hashes taken from outside this project (the issues, other projects' recorded keys)."""


# --- formats --------------------------------------------------------------------------------


@pytest.mark.parametrize("typename", list(ISSUE_HASHES))
def test_type_hashes_computed_by_rosbags_match_jazzy(typename):
    assert ros_msgs.type_hash(typename) == ISSUE_HASHES[typename]
    assert keys.KNOWN_HASHES[typename] == ISSUE_HASHES[typename]


def test_rmw_zenoh_keys_for_jazzy_and_humble():
    assert keys.rmw_zenoh_key(0, "/scan", ros_msgs.LASERSCAN, keys.type_hash_for(ros_msgs.LASERSCAN, "jazzy")) == (
        "0/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828")
    assert keys.rmw_zenoh_key(3, "/vesc/low_level/input/navigation", ros_msgs.ACKERMANN_DRIVE_STAMPED, "TypeHashNotSupported") == (
        "3/vesc/low_level/input/navigation/ackermann_msgs::msg::dds_::AckermannDriveStamped_/TypeHashNotSupported")
    assert keys.type_hash_for(ros_msgs.ACKERMANN_DRIVE_STAMPED, "humble") == "TypeHashNotSupported"
    assert keys.rmw_zenoh_subscription_key(0, "scan", ros_msgs.LASERSCAN) == "0/scan/sensor_msgs::msg::dds_::LaserScan_/*"


def test_ros2dds_keys_drop_the_leading_slash_and_take_a_namespace():
    assert keys.ros2dds_key("/vesc/low_level/input/navigation") == "vesc/low_level/input/navigation"
    assert keys.ros2dds_key("/scan", "car1") == "car1/scan"
    assert keys.ros2dds_key("drive", "/robots/a/") == "robots/a/drive"
    with pytest.raises(ValueError):
        keys.ros2dds_key("/")
    with pytest.raises(ValueError):
        keys.ros2dds_key("/sc*an")


def test_liveliness_token_of_a_jazzy_subscription_gives_the_exact_data_key():
    token = ("@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/12/MS/%/%/ackermann_mux/"
             "%vesc%low_level%input%navigation/ackermann_msgs::msg::dds_::AckermannDriveStamped_/TypeHashNotSupported/::,7:,:,:,,")
    e = keys.parse_token(token)
    assert e is not None and e.kind == "MS" and e.node == "ackermann_mux"
    assert e.topic == "/vesc/low_level/input/navigation"
    assert e.data_key() == "0/vesc/low_level/input/navigation/ackermann_msgs::msg::dds_::AckermannDriveStamped_/TypeHashNotSupported"
    assert keys.find_endpoint([e], "/vesc/low_level/input/navigation", ros_msgs.ACKERMANN_DRIVE_STAMPED) == e
    assert keys.find_endpoint([e], "/drive", ros_msgs.ACKERMANN_DRIVE_STAMPED) is None
    # Node tokens and foreign layouts are not endpoints.
    assert keys.parse_token("@ros2_lv/0/8b20/0/0/NN/%/%/talker") is None
    assert keys.parse_token("wf/car0/alive/mux") is None


def test_our_own_tokens_parse_back():
    t = keys.liveliness_token(0, "abcd", 0, 2, "MP", "wallfollow_car_bridge", "/drive", ros_msgs.ACKERMANN_DRIVE_STAMPED, "TypeHashNotSupported")
    e = keys.parse_token(t)
    assert (e.kind, e.topic, e.type_hash) == ("MP", "/drive", "TypeHashNotSupported")


def test_attachment_is_33_bytes_seq_timestamp_16_gid():
    gid = bytes(range(16))
    raw = attachment.Attachment(42, 1_700_000_000_123_456_789, gid).encode()
    assert len(raw) == 33
    assert struct.unpack_from("<qq", raw) == (42, 1_700_000_000_123_456_789)
    assert raw[16] == 16 and raw[17:] == gid
    back = attachment.decode(raw)
    assert (back.sequence, back.timestamp_ns, back.gid) == (42, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ValueError, match="33 bytes"):
        attachment.decode(raw[:-1])
    with pytest.raises(ValueError, match="length byte"):
        attachment.decode(raw[:16] + b"\x0f" + gid)


def test_scan_cdr_is_little_endian_and_stamps_become_float_seconds():
    from tests.test_codec import make_scan

    scan = make_scan(1081, stamp=1700000000.25)
    scan.ranges[:3] = [np.inf, -np.inf, np.nan]
    cdr = ros_msgs.scan_to_cdr(scan)
    assert cdr[:4] == b"\x00\x01\x00\x00"
    msg = ros_msgs.typestore().deserialize_cdr(cdr, ros_msgs.LASERSCAN)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1700000000, 250_000_000)
    back = ros_msgs.scan_from_cdr(cdr, seq=5)
    assert back.stamp == pytest.approx(1700000000.25, abs=1e-6) and back.seq == 5
    np.testing.assert_array_equal(back.ranges, scan.ranges)
    assert back.angle_increment == pytest.approx(scan.angle_increment, rel=1e-6)


def test_bad_scans_are_refused_with_a_reason():
    from tests.test_codec import make_scan

    cdr = ros_msgs.scan_to_cdr(make_scan(100))
    with pytest.raises(ros_msgs.RosDecodeError, match="malformed CDR"):
        ros_msgs.scan_from_cdr(cdr[:60], 0)
    with pytest.raises(ros_msgs.RosDecodeError, match="not little-endian"):
        ros_msgs.scan_from_cdr(b"\x00\x00\x00\x00" + cdr[4:], 0)
    store = ros_msgs.typestore()
    msg = store.deserialize_cdr(cdr, ros_msgs.LASERSCAN)
    msg.angle_increment = 0.0
    with pytest.raises(ros_msgs.RosDecodeError, match="angle_increment"):
        ros_msgs.scan_from_cdr(bytes(store.serialize_cdr(msg, ros_msgs.LASERSCAN)), 0)


def test_drive_cdr_round_trips():
    cmd = DriveCommand(stamp=12.75, speed=1.25, steering_angle=-0.2, acceleration=0.5)
    back = ros_msgs.drive_from_cdr(ros_msgs.drive_to_cdr(cmd, frame_id="base_link"))
    assert back.speed == pytest.approx(1.25) and back.steering_angle == pytest.approx(-0.2)
    assert back.stamp == pytest.approx(12.75) and back.source == "base_link"


@pytest.mark.parametrize("stamp", [0.0, 1.999999999, 12.5, 1e9 + 0.1])
def test_split_stamp_keeps_nanoseconds_in_range(stamp):
    sec, nsec = ros_msgs.split_stamp(stamp)
    assert 0 <= nsec < 1_000_000_000
    assert sec + nsec * 1e-9 == pytest.approx(stamp, abs=1e-6)


def test_watchdog_keeps_alive_then_sends_zero_speed():
    watchdog = CommandWatchdog(timeout=0.25, rate=20.0)
    assert watchdog.output(0.0).speed == 0.0  # nothing yet: zero
    watchdog.offer(DriveCommand(stamp=5.0, speed=2.0, steering_angle=0.1), now=1.0)
    assert watchdog.output(1.0).speed == 2.0
    assert not watchdog.due(1.02) and watchdog.due(1.051)
    assert watchdog.output(1.2).speed == 2.0  # still live: keep-alive repeats it
    zero = watchdog.output(1.26)
    assert zero.speed == 0.0 and zero.steering_angle == 0.0 and zero.stamp == 5.0


def test_params_refuse_a_slow_drive_rate_and_bad_topic():
    with pytest.raises(ParamError, match="drive_rate"):
        CarBridgeParams().merged({"drive_rate": 4.0})
    with pytest.raises(ParamError, match="drive_topic"):
        CarBridgeParams().merged({"drive_topic": "/bad topic"})
    assert CarBridgeParams().merged({"drive_topic": "/drive"}).drive_topic == "/drive"


# --- a stand-in ROS 2 car -------------------------------------------------------------------


def _router(port: int) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(config)


class StandInCar:
    """Publishes LaserScan CDR on the car's scan key and records what arrives on its drive key."""

    def __init__(self, backend: str, drive_topic: str, namespace: str = "") -> None:
        self.port = free_port()
        self.session = _router(self.port)
        self.backend = backend
        self.received: list[tuple[DriveCommand, bytes | None]] = []
        self.arrivals: list[float] = []
        """time.monotonic() at which each of ``received`` arrived."""
        self.bad: list[str] = []
        self.seq = 0
        self.gid = bytes(range(100, 116))
        self._declared = []
        if backend == "rmw_zenoh":
            # A Humble car: its subscription announces TypeHashNotSupported, the bridge must use that key.
            self.drive_key = keys.rmw_zenoh_key(0, drive_topic, ros_msgs.ACKERMANN_DRIVE_STAMPED, keys.HUMBLE_HASH)
            self.scan_key = keys.rmw_zenoh_key(0, "/scan", ros_msgs.LASERSCAN, keys.HUMBLE_HASH)
            zid = str(self.session.info.zid())
            self._declared.append(self.session.liveliness().declare_token(
                f"@ros2_lv/0/{zid}/0/12/MS/%/%/ackermann_mux/{drive_topic.replace('/', '%')}/"
                f"ackermann_msgs::msg::dds_::AckermannDriveStamped_/{keys.HUMBLE_HASH}/::,7:,:,:,,"))
        else:
            prefix = f"{namespace}/" if namespace else ""
            self.drive_key = prefix + drive_topic.lstrip("/")
            self.scan_key = prefix + "scan"
        self._declared.append(self.session.declare_subscriber(self.drive_key, self._on_drive))

    def _on_drive(self, sample: zenoh.Sample) -> None:
        att = sample.attachment.to_bytes() if sample.attachment is not None else None
        try:
            cmd = ros_msgs.drive_from_cdr(sample.payload.to_bytes())
        except ValueError as exc:
            self.bad.append(str(exc))
            return
        self.arrivals.append(time.monotonic())
        self.received.append((cmd, att))

    def publish_scan(self, stamp: float) -> None:
        from tests.test_codec import make_scan

        self.seq += 1
        payload = ros_msgs.scan_to_cdr(make_scan(270, stamp=stamp, seq=0))
        if self.backend == "rmw_zenoh":
            att = attachment.Attachment(self.seq, time.time_ns(), self.gid).encode()
            self.session.put(self.scan_key, payload, attachment=att)
        else:
            self.session.put(self.scan_key, payload)

    def close(self) -> None:
        for d in self._declared:
            d.undeclare()
        self.session.close()


@pytest.fixture
def bridge_with_car():
    made = []

    def make(backend: str, **params):
        drive_topic = params.get("drive_topic", "/vesc/low_level/input/navigation")
        car = StandInCar(backend, drive_topic, params.get("namespace", ""))
        stack_ep = f"tcp/127.0.0.1:{free_port()}"
        from car_bridge.service import build

        p = CarBridgeParams(backend=backend, car_connect=[f"tcp/127.0.0.1:{car.port}"], ros_distro="jazzy", **params)
        node = build(ZenohSettings(mode="peer", connect=[], listen=[stack_ep]), p)
        thread = threading.Thread(target=node.run, daemon=True)
        thread.start()
        client = StackClient(ZenohSettings(mode="peer", connect=[stack_ep], listen=["tcp/127.0.0.1:0"]))
        made.append((car, node, thread, client))
        return car, node, client

    yield make
    for car, node, thread, client in made:
        client.close()
        node.stop_event.set()
        thread.join(timeout=5)
        car.close()


@pytest.mark.parametrize("backend,params", [
    ("rmw_zenoh", {}),
    ("ros2dds", {"namespace": "car1", "drive_topic": "/drive"}),
])
def test_stand_in_car_gets_drive_messages_and_we_get_its_scans(bridge_with_car, backend, params):
    car, node, client = bridge_with_car(backend, **params)
    scans = client.tap(SCAN)
    drive = client.publisher(DRIVE_OUT)
    if backend == "rmw_zenoh":  # the exact key comes from the car's liveliness token (Humble hash)
        assert wait_for(lambda: node.shell.link.drive_key == car.drive_key, 10), node.shell.link.drive_key

    # Scans: the car publishes CDR, the stack sees our LaserScan with float-second stamps.
    def scan_arrived():
        car.publish_scan(1700000000.5 + car.seq * 0.025)
        return scans.latest

    got = wait_for(scan_arrived, 10, interval=0.05)
    assert got is not None, "no scan crossed the bridge"
    assert got.ranges.size == 270 and got.frame_id == "laser"
    k = (got.stamp - 1700000000.5) / 0.025  # (sec, nanosec) -> float seconds: one of the stamps sent
    assert abs(k - round(k)) < 1e-3 and 0 <= round(k) < car.seq, got.stamp
    if backend == "rmw_zenoh":
        assert 1 <= got.seq <= car.seq  # rmw_zenoh's sequence number travels in the attachment

    # Drive: our mux output reaches the car as AckermannDriveStamped, with the attachment on rmw_zenoh.
    last_sent = [0.0]

    def commanded():
        drive(DriveCommand(stamp=got.stamp, seq=got.seq, source="autonomy", speed=1.3, steering_angle=0.12))
        last_sent[0] = time.monotonic()
        return any(abs(c.speed - 1.3) < 1e-6 for c, _ in car.received)

    assert wait_for(commanded, 10, interval=0.02), f"car got {len(car.received)} drive messages, bad: {car.bad[:3]}"
    cmd, att = next((c, a) for c, a in car.received if abs(c.speed - 1.3) < 1e-6)
    assert cmd.steering_angle == pytest.approx(0.12) and cmd.stamp == pytest.approx(got.stamp, abs=1e-6)
    if backend == "rmw_zenoh":
        assert att is not None and len(att) == 33 and att[16] == 16
        seqs = [attachment.decode(a).sequence for _, a in car.received]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    else:
        assert att is None

    # The mux goes silent: the bridge keeps the car fed (above 5 Hz) and sends zero speed by itself
    # once the mux has been quiet for its command_timeout (0.25 s), at its next drive tick.
    quiet = last_sent[0]
    n = next((i for i, t in enumerate(car.arrivals) if t > quiet), len(car.arrivals))
    timeout, period = node.params.command_timeout, 1.0 / node.params.drive_rate
    time.sleep(timeout + 1.0)
    got = list(zip(car.arrivals[n:], (c.speed for c, _ in car.received[n:])))
    first_zero = next((t for t, v in got if v == 0.0), None)
    assert first_zero is not None, [v for _, v in got][:20]
    assert timeout <= first_zero - quiet <= timeout + period + 0.1, f"zero speed {first_zero - quiet:.3f} s after the mux went quiet"
    assert all(abs(v - 1.3) < 1e-6 for t, v in got if t < first_zero) and all(v == 0.0 for t, v in got if t >= first_zero)
    gaps = np.diff([quiet] + [t for t, _ in got])
    assert gaps.max() < 1 / 5, f"the car went {gaps.max():.3f} s without a drive message"
    assert not car.bad


def test_bridge_sends_zero_speed_when_it_stops(bridge_with_car):
    car, node, client = bridge_with_car("ros2dds")
    drive = client.publisher(DRIVE_OUT)
    assert wait_for(lambda: (drive(DriveCommand(stamp=1.0, speed=2.0)), any(c.speed == 2.0 for c, _ in car.received))[1], 10)
    for _ in range(5):
        drive(DriveCommand(stamp=1.0, speed=2.0))
    node.stop_event.set()
    stopped = time.monotonic()
    assert wait_for(lambda: car.received and car.received[-1][0].speed == 0.0, 1.0), "no zero speed within 1 s of the stop"
    zero_at = next(t for t, (c, _) in zip(car.arrivals, car.received) if t >= stopped and c.speed == 0.0)
    assert zero_at - stopped <= 1.0


def test_car_on_the_stacks_own_network_needs_no_second_session():
    """car_connect empty: the car's keys are reached through the stack's own zenoh session."""
    from car_bridge.service import build

    stack_ep = f"tcp/127.0.0.1:{free_port()}"
    node = build(ZenohSettings(mode="peer", connect=[], listen=[stack_ep]), CarBridgeParams(backend="ros2dds", drive_topic="/drive"))
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([stack_ep]))
    car = zenoh.open(config)
    client = StackClient(ZenohSettings(mode="peer", connect=[stack_ep], listen=["tcp/127.0.0.1:0"]))
    try:
        got = []
        sub = car.declare_subscriber("drive", lambda s: got.append(ros_msgs.drive_from_cdr(s.payload.to_bytes())))
        scans = client.tap(SCAN)
        from tests.test_codec import make_scan

        assert wait_for(lambda: (car.put("scan", ros_msgs.scan_to_cdr(make_scan(50, stamp=3.5))), scans.latest)[1], 10)
        assert scans.latest.stamp == pytest.approx(3.5)
        assert wait_for(lambda: got, 10)  # keep-alives (zero speed: no mux) reach the car
        assert all(c.speed == 0.0 for c in got)
        sub.undeclare()
    finally:
        client.close()
        node.stop_event.set()
        thread.join(timeout=5)
        car.close()


# --- the last check before the car ------------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from schemas import car as car_facts  # noqa: E402
from car_bridge.gate import BRIDGE_JITTER_S, ROS_STAMP_END_S, OutputGuard  # noqa: E402

_any = st.one_of(st.floats(-1e300, 1e300), st.floats(-10.0, 10.0), st.sampled_from([0.0, 25.0, -50.0, 4.0, -0.34]))
_stamps = st.one_of(st.floats(-1e300, 1e300), st.floats(0.0, 3e9), st.sampled_from([2.0**31, 2.0**31 - 1, 2.0**31 - 0.4, -1.0, 0.0]))


def _within(out: DriveCommand) -> None:
    assert abs(out.speed) <= car_facts.MAX_SPEED_MPS and abs(out.steering_angle) <= car_facts.MAX_STEERING_RAD
    assert 0.0 <= out.stamp < ROS_STAMP_END_S
    msg = ros_msgs.drive_to_cdr(out)  # the message the car gets: it encodes, and decodes finite and within limits
    back = ros_msgs.drive_from_cdr(msg)
    assert abs(back.speed) <= car_facts.MAX_SPEED_MPS + 1e-6 and abs(back.steering_angle) <= car_facts.MAX_STEERING_RAD + 1e-6
    assert abs(back.acceleration) <= car_facts.MAX_ACCEL_MPS2 + 1e-6 and back.jerk == 0.0
    assert abs(back.steering_angle_velocity) <= car_facts.MAX_STEERING_RATE_RADPS + 1e-6


@settings(max_examples=300, deadline=None)
@given(steps=st.lists(st.tuples(_any, _any, _any, _stamps, st.floats(0.0, 0.2), st.booleans()), min_size=1, max_size=30))
def test_any_command_reaches_the_car_within_its_limits_with_a_stamp_ros_can_hold(steps):
    """Whatever drive/out says (values, stamps) and whether the mux is live or silent, what the
    car gets is within its limits, moves no faster than the car (plus the bridge's jitter slack)
    and carries a stamp an int32 second can hold."""
    guard, watchdog, now = OutputGuard(), CommandWatchdog(), 10.0
    prev_speed = prev_steer = 0.0
    for speed, steering, accel, stamp, dt, silent in steps:
        # beyond physics too (the codec refuses those, schemas/messages.py): built without validation
        watchdog.offer(DriveCommand.model_construct(stamp=stamp, seq=0, source="", speed=speed, steering_angle=steering, acceleration=accel,
                                                jerk=accel, steering_angle_velocity=accel), now)
        span = dt + BRIDGE_JITTER_S
        now += dt + (1.0 if silent else 0.0)
        out = guard.apply(watchdog.output(now), now)
        _within(out)
        span = (1.0 if silent else 0.0) + span
        base = abs(prev_speed) if prev_speed * out.speed > 0 else 0.0
        assert abs(out.speed) <= base + car_facts.MAX_ACCEL_MPS2 * span + 1e-9
        assert abs(out.steering_angle - prev_steer) <= car_facts.MAX_STEERING_RATE_RADPS * span + 1e-9
        if silent:
            assert out.speed == 0.0  # the mux went quiet: zero at once
        prev_speed, prev_steer = out.speed, out.steering_angle
    assert watchdog.last_stamp < ROS_STAMP_END_S


def test_a_stamp_past_2_to_the_31_does_not_break_the_zero_speed_messages():
    watchdog, guard = CommandWatchdog(), OutputGuard()
    watchdog.offer(DriveCommand(stamp=100.0, speed=0.5), 0.0)
    guard.apply(watchdog.output(0.0), 0.0)
    watchdog.offer(DriveCommand(stamp=2.0**31 + 5, speed=25.0, steering_angle=-1.5), 0.1)
    out = guard.apply(watchdog.output(0.1), 0.1)
    # from standstill: 3.5 m/s^2 over 0.02 s of slack, then over 0.1 s + 0.02 s; steering to its limit
    assert out.stamp == 100.0 and out.speed == pytest.approx(car_facts.MAX_ACCEL_MPS2 * (0.02 + 0.12))
    assert out.steering_angle == -car_facts.MAX_STEERING_RAD
    zero = guard.apply(watchdog.output(1.0), 1.0)  # the mux went silent
    assert zero.speed == 0.0 and zero.stamp == 100.0
    ros_msgs.drive_to_cdr(zero)  # used to raise struct.error for good once such a stamp was seen
    assert guard.clamped == 2


def test_the_bridge_clamps_an_absurd_command_and_keeps_feeding_the_car(bridge_with_car):
    car, node, client = bridge_with_car("ros2dds")
    drive = client.publisher(DRIVE_OUT)

    def absurd():
        # beyond the car, within physics (the codec refuses -50 rad or 1e9 m/s^2: tests/test_codec.py)
        drive(DriveCommand(stamp=2.0**31 + 0.5, speed=25.0, steering_angle=-1.5, acceleration=90.0, steering_angle_velocity=-90.0))
        return any(c.speed == pytest.approx(car_facts.MAX_SPEED_MPS) for c, _ in car.received)

    assert wait_for(absurd, 15, interval=0.02), f"the car never got the clamped command; bad: {car.bad[:3]}"
    assert not car.bad
    got = [c for c, _ in car.received]
    assert all(abs(c.speed) <= car_facts.MAX_SPEED_MPS + 1e-6 and abs(c.steering_angle) <= car_facts.MAX_STEERING_RAD + 1e-6 for c in got)
    assert all(0.0 <= c.stamp < 2.0**31 for c in got)
    assert any(c.steering_angle == pytest.approx(-car_facts.MAX_STEERING_RAD) for c in got)
    # the mux goes silent: zero speed still reaches the car (the int32 stamp overflow broke this for good)
    n = len(car.received)
    assert wait_for(lambda: len(car.received) > n + 2 and car.received[-1][0].speed == 0.0, 10)
    assert not car.bad
    assert node.health().clamped > 0


# --- odometry: nav_msgs/Odometry from the car, CDR written by hand from the .msg definition -----


def odometry_cdr(sec: int, nanosec: int, frame_id: str, child: str, position, quaternion, linear, angular) -> bytes:
    """nav_msgs/msg/Odometry as little-endian plain CDR, field by field from its definition (not
    from rosbags, not from our encoder): std_msgs/Header (builtin_interfaces/Time: int32 sec,
    uint32 nanosec; string frame_id), string child_frame_id, PoseWithCovariance (Point x y z,
    Quaternion x y z w, float64[36]), TwistWithCovariance (Vector3 linear, Vector3 angular,
    float64[36]). CDR aligns each primitive to its size, counted from after the 4-byte header; a
    string is a uint32 length including its NUL, then the bytes and the NUL."""
    body = bytearray()

    def align(n: int) -> None:
        body.extend(b"\0" * (-len(body) % n))

    def put(fmt: str, *values) -> None:
        align(struct.calcsize("<" + fmt[-1]))
        body.extend(struct.pack(fmt, *values))

    def string(text: str) -> None:
        raw = text.encode() + b"\0"
        put("<I", len(raw))
        body.extend(raw)

    put("<i", sec)
    put("<I", nanosec)
    string(frame_id)
    string(child)
    put("<7d", *position, *quaternion)
    put("<36d", *([0.0] * 36))
    put("<6d", *linear, *angular)
    put("<36d", *([0.0] * 36))
    return b"\x00\x01\x00\x00" + bytes(body)


def test_hand_written_odometry_cdr_decodes_to_our_odometry():
    yaw = 2.5
    payload = odometry_cdr(1700000000, 250_000_000, "odom", "base_link", (1.5, -2.0, 0.0),
                           (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)), (1.2, -0.1, 0.0), (0.0, 0.0, 0.4))
    odom = ros_msgs.odom_from_cdr(payload, seq=7, source="/vesc/odom")
    assert (odom.stamp, odom.seq, odom.frame_id, odom.child_frame_id) == (pytest.approx(1700000000.25), 7, "odom", "base_link")
    assert (odom.x, odom.y, odom.yaw) == (1.5, -2.0, pytest.approx(yaw))
    assert (odom.speed, odom.lateral_speed, odom.yaw_rate, odom.source) == (1.2, -0.1, 0.4, "/vesc/odom")
    with pytest.raises(ros_msgs.RosDecodeError, match="not a rotation"):
        ros_msgs.odom_from_cdr(odometry_cdr(0, 0, "odom", "base_link", (0, 0, 0), (0, 0, 0, 0), (0, 0, 0), (0, 0, 0)), 1)
    with pytest.raises(ros_msgs.RosDecodeError, match="malformed|contract"):
        ros_msgs.odom_from_cdr(payload[:60], 1)


@pytest.mark.parametrize("backend,params", [
    ("rmw_zenoh", {}),
    ("ros2dds", {"namespace": "car1", "drive_topic": "/drive"}),
])
def test_the_cars_odometry_crosses_the_bridge_and_garbage_is_counted(bridge_with_car, backend, params):
    car, node, client = bridge_with_car(backend, **params)
    odoms = client.tap(ODOM)
    if backend == "rmw_zenoh":  # a Jazzy car's key, its hash as ROS computes it
        key = keys.rmw_zenoh_key(0, "/vesc/odom", ros_msgs.ODOMETRY, ISSUE_HASHES[ros_msgs.ODOMETRY])
    else:
        key = "car1/vesc/odom"
    quarter = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))  # yaw +90 degrees

    def sent() -> bool:
        car.session.put(key, odometry_cdr(12, 500_000_000, "odom", "base_link", (3.0, 4.0, 0.0), quarter, (0.8, 0.0, 0.0), (0.0, 0.0, 0.2)))
        return odoms.latest is not None

    assert wait_for(sent, 10, interval=0.05), "no odometry crossed the bridge"
    got = odoms.latest
    assert (got.x, got.y, got.speed, got.yaw_rate, got.stamp) == (3.0, 4.0, 0.8, 0.2, 12.5)
    assert got.yaw == pytest.approx(math.pi / 2) and got.source == "/vesc/odom"
    before = node.health().rejected
    car.session.put(key, b"\x00\x01\x00\x00garbage")
    assert wait_for(lambda: node.health().rejected > before, 5), "a malformed odometry message was not counted"
    assert wait_for(sent, 5, interval=0.05)  # and the bridge carries on
