"""ROS 2 messages as CDR bytes, made and read by ``rosbags`` (no ROS install needed).

sensor_msgs/LaserScan comes with rosbags' ROS 2 type store; ackermann_msgs is not a core package, so
its two types are registered here from their ``.msg`` text. Converters map between the ROS messages
and our schemas: a ROS 2 stamp is builtin_interfaces/Time (sec, nanosec), ours is float seconds.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from pydantic import ValidationError

from schemas.messages import DriveCommand, LaserScan, Odometry
from schemas.validation import format_validation_error

LASERSCAN = "sensor_msgs/msg/LaserScan"
ACKERMANN_DRIVE = "ackermann_msgs/msg/AckermannDrive"
ACKERMANN_DRIVE_STAMPED = "ackermann_msgs/msg/AckermannDriveStamped"
ODOMETRY = "nav_msgs/msg/Odometry"

ACKERMANN_DRIVE_MSG = """\
float32 steering_angle
float32 steering_angle_velocity
float32 speed
float32 acceleration
float32 jerk
"""
ACKERMANN_DRIVE_STAMPED_MSG = """\
std_msgs/Header header
AckermannDrive drive
"""

CDR_LE_HEADER = b"\x00\x01\x00\x00"
"""Encapsulation header of little-endian plain CDR, the first 4 bytes of every payload."""


class RosDecodeError(ValueError):
    """CDR bytes that are not a usable message of the expected ROS type; the text says why."""


@lru_cache(maxsize=1)
def typestore():
    """The ROS 2 (Jazzy) type store with ackermann_msgs added. The CDR layout of both types is the
    same in Humble and Jazzy; only rmw_zenoh's key (type hash) differs."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    types.update(get_types_from_msg(ACKERMANN_DRIVE_MSG, ACKERMANN_DRIVE))
    types.update(get_types_from_msg(ACKERMANN_DRIVE_STAMPED_MSG, ACKERMANN_DRIVE_STAMPED))
    store.register(types)
    return store


def type_hash(typename: str) -> str:
    """RIHS01 hash of a type as ROS 2 Iron+ computes it (rmw_zenoh puts it in the key)."""
    return typestore().hash_rihs01(typename)


def split_stamp(stamp: float) -> tuple[int, int]:
    """Float seconds -> builtin_interfaces/Time (sec, nanosec), nanosec in [0, 1e9)."""
    sec = math.floor(stamp)
    nanosec = int(round((stamp - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), nanosec


def _header(stamp: float, frame_id: str):
    store = typestore()
    sec, nanosec = split_stamp(stamp)
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id)


def _deserialize(payload: bytes | memoryview, typename: str):
    data = bytes(payload)
    if len(data) < 4:
        raise RosDecodeError(f"{typename}: {len(data)} bytes is shorter than the CDR header")
    if data[:4] != CDR_LE_HEADER:
        raise RosDecodeError(f"{typename}: CDR header {data[:4].hex()} is not little-endian CDR (00010000)")
    try:
        return typestore().deserialize_cdr(data, typename)
    except Exception as exc:  # rosbags raises struct/index/value errors on short or garbled data
        raise RosDecodeError(f"{typename}: malformed CDR ({type(exc).__name__}: {exc})") from None


# --- sensor_msgs/LaserScan -------------------------------------------------------------------


def scan_to_cdr(scan: LaserScan) -> bytes:
    """Our LaserScan -> sensor_msgs/msg/LaserScan CDR (the stand-in car and replays use this)."""
    store = typestore()
    msg = store.types[LASERSCAN](
        header=_header(scan.stamp, scan.frame_id),
        angle_min=scan.angle_min, angle_max=scan.angle_max, angle_increment=scan.angle_increment,
        time_increment=scan.time_increment, scan_time=scan.scan_time,
        range_min=scan.range_min, range_max=scan.range_max,
        ranges=np.ascontiguousarray(scan.ranges, dtype=np.float32),
        intensities=np.ascontiguousarray(scan.intensities, dtype=np.float32),
    )
    return bytes(store.serialize_cdr(msg, LASERSCAN))


def ros_scan_to_schema(msg, seq: int) -> LaserScan:
    """A deserialized ROS LaserScan (ROS 1 or 2) -> our LaserScan; ``seq`` is ours (ROS 2 has none).

    Raises RosDecodeError when the scan breaks our contract (zero increment, bad limits, ...)."""
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    ranges = np.asarray(msg.ranges, dtype=np.float32)
    intensities = np.asarray(msg.intensities, dtype=np.float32)
    if intensities.size not in (0, ranges.size):
        raise RosDecodeError(f"LaserScan has {intensities.size} intensities for {ranges.size} ranges")
    if intensities.size and np.isnan(intensities).any():
        raise RosDecodeError("LaserScan intensities contain NaN")
    try:
        return LaserScan(
            stamp=stamp, frame_id=msg.header.frame_id, seq=seq,
            angle_min=msg.angle_min, angle_max=msg.angle_max, angle_increment=msg.angle_increment,
            time_increment=msg.time_increment, scan_time=msg.scan_time,
            range_min=msg.range_min, range_max=msg.range_max, ranges=ranges, intensities=intensities,
        )
    except ValidationError as exc:
        problems = format_validation_error(exc, limit=5)
        raise RosDecodeError(f"LaserScan breaks the contract: {problems}") from None


def scan_from_cdr(payload: bytes | memoryview, seq: int) -> LaserScan:
    return ros_scan_to_schema(_deserialize(payload, LASERSCAN), seq)


# --- ackermann_msgs/AckermannDriveStamped ----------------------------------------------------


def drive_to_cdr(cmd: DriveCommand, stamp: float | None = None, frame_id: str = "base_link") -> bytes:
    """Our DriveCommand -> ackermann_msgs/msg/AckermannDriveStamped CDR. ``stamp`` defaults to the
    command's own stamp (the scan it answers, on the car's clock)."""
    store = typestore()
    drive = store.types[ACKERMANN_DRIVE](
        steering_angle=cmd.steering_angle, steering_angle_velocity=cmd.steering_angle_velocity,
        speed=cmd.speed, acceleration=cmd.acceleration, jerk=cmd.jerk,
    )
    msg = store.types[ACKERMANN_DRIVE_STAMPED](header=_header(cmd.stamp if stamp is None else stamp, frame_id), drive=drive)
    return bytes(store.serialize_cdr(msg, ACKERMANN_DRIVE_STAMPED))


def drive_from_cdr(payload: bytes | memoryview) -> DriveCommand:
    """AckermannDriveStamped CDR -> DriveCommand (used by the stand-in car in tests and by replays)."""
    msg = _deserialize(payload, ACKERMANN_DRIVE_STAMPED)
    d = msg.drive
    values = [d.speed, d.steering_angle, d.acceleration, d.jerk, d.steering_angle_velocity]
    if not all(math.isfinite(v) for v in values):
        raise RosDecodeError(f"AckermannDrive holds non-finite values {values}")
    return DriveCommand(
        stamp=msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, source=msg.header.frame_id,
        speed=d.speed, steering_angle=d.steering_angle, acceleration=d.acceleration, jerk=d.jerk,
        steering_angle_velocity=d.steering_angle_velocity,
    )


# --- nav_msgs/Odometry -------------------------------------------------------------------------


def ros_odom_to_schema(msg, seq: int, source: str = "") -> Odometry:
    """A deserialized nav_msgs/Odometry -> our Odometry in 2D: yaw from the orientation quaternion,
    the twist's linear x, y and angular z. Raises RosDecodeError on non-finite or unnormalisable
    values."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    norm = math.sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z)
    if not math.isfinite(norm) or norm < 1e-9:
        raise RosDecodeError(f"Odometry orientation ({q.x}, {q.y}, {q.z}, {q.w}) is not a rotation")
    w, x, y, z = q.w / norm, q.x / norm, q.y / norm, q.z / norm
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    try:
        return Odometry(
            stamp=msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, seq=seq,
            frame_id=msg.header.frame_id or "odom", child_frame_id=msg.child_frame_id or "base_link",
            x=p.x, y=p.y, yaw=yaw, speed=lin.x, lateral_speed=lin.y, yaw_rate=ang.z, source=source,
        )
    except ValidationError as exc:
        raise RosDecodeError(f"Odometry breaks the contract: {format_validation_error(exc, limit=5)}") from None


def odom_from_cdr(payload: bytes | memoryview, seq: int, source: str = "") -> Odometry:
    return ros_odom_to_schema(_deserialize(payload, ODOMETRY), seq, source)
