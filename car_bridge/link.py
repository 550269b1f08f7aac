"""The zenoh side of the car bridge: one link to the car per backend (thin; formats live in
keys.py, attachment.py and ros_msgs.py).

Scans are converted inside the zenoh callback and republished at once: the conversion is pure and
the put is non-blocking (congestion DROP), so the scan does not wait for the service thread. Drive
messages go out from the service thread only.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import zenoh

from schemas.messages import DriveCommand, LaserScan, Odometry
from schemas.params import CarBridgeParams
from car_bridge import attachment, keys, ros_msgs
from services.runtime.zenoh_config import ZenohSettings, open_session

ROS_NODE_NAME = "wallfollow_car_bridge"


class CarLink:
    """Subscribes the car's LaserScan and Odometry, publishes AckermannDriveStamped; the session may
    be the stack's own (``car_connect`` empty) or a client session to the car's router."""

    def __init__(self, stack_session: zenoh.Session, p: CarBridgeParams,
                 on_scan: Callable[[LaserScan], None], on_error: Callable[[str], None],
                 stop: threading.Event | None = None, log: Callable[[str], None] = print,
                 on_odom: Callable[[Odometry], None] | None = None) -> None:
        self.p = p
        self.on_scan = on_scan
        self.on_odom = on_odom
        self.on_error = on_error
        self.log = log
        self.own_session = bool(p.car_connect)
        if self.own_session:
            settings = ZenohSettings(mode=p.car_mode, connect=list(p.car_connect), listen=list(p.car_listen))
            self.session = open_session(settings, stop, log=log)
        else:
            self.session = stack_session
        self.scans_in = 0
        self.odoms_in = 0
        self._odom_seq = 0
        self.drives_out = 0
        self._declared: list = []
        self._seq = 0
        self.drive_key = ""
        self._pub = None

    # --- helpers for subclasses ------------------------------------------------------------

    def _handle_scan_payload(self, payload: bytes, seq: int | None) -> None:
        if seq is None:
            self._seq += 1
            seq = self._seq
        try:
            scan = ros_msgs.scan_from_cdr(payload, seq)
        except ros_msgs.RosDecodeError as exc:
            self.on_error(f"car scan: {exc}")
            return
        self.scans_in += 1
        self.on_scan(scan)

    def _handle_odom_payload(self, payload: bytes, seq: int | None) -> None:
        if seq is None:
            self._odom_seq += 1
            seq = self._odom_seq
        try:
            odom = ros_msgs.odom_from_cdr(payload, seq, source=self.p.odom_topic)
        except ros_msgs.RosDecodeError as exc:
            self.on_error(f"car odometry: {exc}")
            return
        self.odoms_in += 1
        if self.on_odom is not None:
            self.on_odom(odom)

    def _declare_drive(self, key: str) -> None:
        if self._pub is not None:
            self._pub.undeclare()
        self._pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP, express=True)
        self.drive_key = key
        self.log(f"drive -> {key}")

    def send(self, cmd: DriveCommand) -> None:
        raise NotImplementedError

    def poll(self) -> None:
        """Called from the service thread now and then (discovery follow-up)."""

    def close(self) -> None:
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:
                pass
        if self._pub is not None:
            try:
                self._pub.undeclare()
            except Exception:
                pass
        if self.own_session:
            try:
                self.session.close()
            except Exception:
                pass


class Ros2DdsLink(CarLink):
    """zenoh-bridge-ros2dds: key = ROS name without the leading slash (under the namespace), raw CDR."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        scan_key = keys.ros2dds_key(self.p.scan_topic, self.p.namespace)
        self._declared.append(self.session.declare_subscriber(scan_key, lambda s: self._handle_scan_payload(s.payload.to_bytes(), None)))
        self.log(f"scan <- {scan_key}")
        odom_key = keys.ros2dds_key(self.p.odom_topic, self.p.namespace)
        self._declared.append(self.session.declare_subscriber(odom_key, lambda s: self._handle_odom_payload(s.payload.to_bytes(), None)))
        self.log(f"odom <- {odom_key}")
        self._declare_drive(keys.ros2dds_key(self.p.drive_topic, self.p.namespace))

    def send(self, cmd: DriveCommand) -> None:
        self._pub.put(ros_msgs.drive_to_cdr(cmd, frame_id=self.p.drive_frame_id))
        self.drives_out += 1


class RmwZenohLink(CarLink):
    """rmw_zenoh: hashed keys, CDR with the 33-byte attachment, discovery by liveliness tokens."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        p = self.p
        self.gid = attachment.new_gid()
        self._endpoints: dict[str, keys.Endpoint] = {}
        self._lock = threading.Lock()
        scan_key = keys.rmw_zenoh_subscription_key(p.domain_id, p.scan_topic, ros_msgs.LASERSCAN)
        self._declared.append(self.session.declare_subscriber(scan_key, self._on_scan_sample))
        self.log(f"scan <- {scan_key}")
        odom_key = keys.rmw_zenoh_subscription_key(p.domain_id, p.odom_topic, ros_msgs.ODOMETRY)
        self._declared.append(self.session.declare_subscriber(odom_key, self._on_odom_sample))
        self.log(f"odom <- {odom_key}")
        self.fallback_key = keys.rmw_zenoh_key(p.domain_id, p.drive_topic, ros_msgs.ACKERMANN_DRIVE_STAMPED,
                                               keys.type_hash_for(ros_msgs.ACKERMANN_DRIVE_STAMPED, p.ros_distro))
        zid = str(self.session.info.zid())
        self._zid = zid  # set before the token subscriber: its history arrives on another thread at once
        self._declared.append(self.session.liveliness().declare_subscriber(keys.discovery_key(p.domain_id), self._on_token, history=True))
        self._tokens: list = [self.session.liveliness().declare_token(
            "/".join([keys.LIVELINESS_PREFIX, str(p.domain_id), zid, "0", "0", "NN", "%", "%", ROS_NODE_NAME]))]
        self._tokens.append(self.session.liveliness().declare_token(keys.liveliness_token(
            p.domain_id, zid, 0, 1, "MS", ROS_NODE_NAME, p.scan_topic, ros_msgs.LASERSCAN,
            keys.type_hash_for(ros_msgs.LASERSCAN, p.ros_distro))))
        self._tokens.append(self.session.liveliness().declare_token(keys.liveliness_token(
            p.domain_id, zid, 0, 3, "MS", ROS_NODE_NAME, p.odom_topic, ros_msgs.ODOMETRY,
            keys.type_hash_for(ros_msgs.ODOMETRY, p.ros_distro))))
        self._pub_token = None
        self._chosen = ""
        self.poll()

    def _sequence(self, sample: zenoh.Sample, what: str) -> int | None:
        """rmw_zenoh's sequence number from the sample's attachment; None without a usable one."""
        if sample.attachment is None:
            return None
        try:
            seq = attachment.decode(sample.attachment.to_bytes()).sequence
        except ValueError as exc:
            self.on_error(f"car {what} attachment: {exc}")
            return None
        return seq if seq >= 0 else None

    def _on_scan_sample(self, sample: zenoh.Sample) -> None:
        self._handle_scan_payload(sample.payload.to_bytes(), self._sequence(sample, "scan"))

    def _on_odom_sample(self, sample: zenoh.Sample) -> None:
        self._handle_odom_payload(sample.payload.to_bytes(), self._sequence(sample, "odometry"))

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        endpoint = keys.parse_token(key)
        if endpoint is None or self._zid in key:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._endpoints[key] = endpoint
            else:
                self._endpoints.pop(key, None)

    def discovered(self) -> keys.Endpoint | None:
        with self._lock:
            endpoints = list(self._endpoints.values())
        return keys.find_endpoint(endpoints, self.p.drive_topic, ros_msgs.ACKERMANN_DRIVE_STAMPED)

    def poll(self) -> None:
        found = self.discovered()
        key = found.data_key() if found is not None else self.fallback_key
        if key == self._chosen:
            return
        self._chosen = key
        self._declare_drive(key)
        if found is not None:
            self.log(f"drive topic {self.p.drive_topic} discovered: {found.kind} of node {found.node}, hash {found.type_hash}")
        if self._pub_token is not None:
            self._pub_token.undeclare()
        type_hash = key.rsplit("/", 1)[-1]
        self._pub_token = self.session.liveliness().declare_token(keys.liveliness_token(
            self.p.domain_id, self._zid, 0, 2, "MP", ROS_NODE_NAME, self.p.drive_topic, ros_msgs.ACKERMANN_DRIVE_STAMPED, type_hash))

    def send(self, cmd: DriveCommand) -> None:
        self.drives_out += 1
        att = attachment.Attachment(self.drives_out, time.time_ns(), self.gid).encode()
        self._pub.put(ros_msgs.drive_to_cdr(cmd, frame_id=self.p.drive_frame_id), attachment=att)

    def close(self) -> None:
        for t in self._tokens + ([self._pub_token] if self._pub_token is not None else []):
            try:
                t.undeclare()
            except Exception:
                pass
        super().close()


def open_link(stack_session: zenoh.Session, p: CarBridgeParams, **kw) -> CarLink:
    cls = RmwZenohLink if p.backend == "rmw_zenoh" else Ros2DdsLink
    return cls(stack_session, p, **kw)
