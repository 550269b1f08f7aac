"""Car bridge service: the sim bridge's stand-in for a real ROS 2 car.

Car LaserScan -> our SCAN; our DRIVE_OUT -> the car's AckermannDriveStamped input, at least
``drive_rate`` times a second, zero speed when the mux has been silent for ``command_timeout``, and
a last zero-speed message when the service stops. Every message to the car goes through
``OutputGuard`` (gate.py): the car's limits again and a stamp ROS can represent; health counts the
changed ones (``ServiceHealth.clamped``).
"""

from __future__ import annotations

import time
from typing import Any

from schemas.messages import DriveCommand, LaserScan
from schemas.params import CarBridgeParams
from schemas.topics import DRIVE_OUT, ODOM, SCAN
from car_bridge.gate import CommandWatchdog, OutputGuard
from car_bridge.link import CarLink, open_link
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings

_LINK_FIELDS = ("backend", "car_connect", "car_mode", "domain_id", "ros_distro", "namespace", "scan_topic", "drive_topic", "odom_topic")


class CarBridge:
    """The car bridge service's state: the link to the car, the drive gate (what the car is told
    and when) and the output guard (the last check on every message to the car)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        p: CarBridgeParams = node.params
        self.watchdog = CommandWatchdog(timeout=p.command_timeout, rate=p.drive_rate)
        self.guard = OutputGuard()
        self.scan_out = node.publisher(SCAN)
        self.odom_out = node.publisher(ODOM)
        self.link: CarLink | None = None
        self.timer: Any = None
        """The drive timer (set by ``build``): every 1/drive_rate s."""
        self.relink(p)

    def relink(self, p: CarBridgeParams) -> None:
        if self.link is not None:
            self.link.close()
        self.link = open_link(self.node.session, p, on_scan=self.on_car_scan, on_error=self.node.reject,
                              stop=self.node.stop_event, log=self.node.log, on_odom=self.odom_out.put)

    def on_car_scan(self, scan: LaserScan) -> None:
        """Runs in the car session's callback: forward at once (see link.py)."""
        self.watchdog.saw_stamp(scan.stamp)
        self.scan_out.put(scan)

    def send(self, cmd: DriveCommand, now: float) -> None:
        self.link.send(self.guard.apply(cmd, now))

    def on_drive(self, cmd: DriveCommand) -> None:
        now = time.monotonic()
        self.watchdog.offer(cmd, now)
        self.send(self.watchdog.output(now), now)

    def tick(self) -> None:
        now = time.monotonic()
        if self.watchdog.due(now) or not self.watchdog.live(now):
            self.send(self.watchdog.output(now), now)

    def discovery(self) -> None:
        self.link.poll()

    def health_extra(self) -> dict[str, int]:
        """The car bridge's own health field: messages to the car the guard changed."""
        return {"clamped": self.guard.clamped}

    def on_params(self, old: CarBridgeParams, new: CarBridgeParams) -> None:
        self.watchdog.timeout, self.watchdog.rate = new.command_timeout, new.drive_rate
        self.timer.period = 1.0 / new.drive_rate
        if any(getattr(old, f) != getattr(new, f) for f in _LINK_FIELDS):
            self.relink(new)

    def close(self) -> None:
        """A last zero-speed command to the car, then close the link (node.on_close: the Node's
        session is still open)."""
        if self.link is None:
            return
        try:
            self.send(DriveCommand(stamp=self.watchdog.last_stamp, source="car_bridge_stop", speed=0.0), time.monotonic())
        except Exception:
            pass
        self.link.close()
        self.link = None


def build(settings: ZenohSettings, params: CarBridgeParams | None = None) -> Node:
    node = Node("car_bridge", settings, params or CarBridgeParams())
    bridge = CarBridge(node)
    node.health_extra = bridge.health_extra
    node.subscribe(DRIVE_OUT, bridge.on_drive)
    bridge.timer = node.every(1.0 / node.params.drive_rate, bridge.tick)
    node.every(0.5, bridge.discovery)
    node.on_params = bridge.on_params
    node.on_close = bridge.close
    node.shell = bridge
    return node
