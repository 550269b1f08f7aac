"""Safety service: reads raw scans (not perception), so it stops the car even when perception is
slow or dead. Publishes SafetyStatus for every scan (with the governor's speed limit, which the
mux enforces on autonomy) and a zero-speed command at the safety priority while a stop holds, or
while no fresh scan (one whose stamp advances) has arrived for ``scan_timeout``. The speed and
steering that the rules use are the mux's output (what the car is actually told to do)."""

from __future__ import annotations

import time

from schemas.messages import DriveCommand, LaserScan, SafetyStatus
from schemas.params import SafetyParams
from schemas.topics import DRIVE_OUT, DRIVE_SAFETY, SAFETY_STATUS, SCAN
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings
from services.safety.core import SafetyCore


class SafetyShell:
    """The service's state: what the mux last sent out and when the last fresh scan arrived."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.core = SafetyCore()
        self.stop_out = node.publisher(DRIVE_SAFETY)
        self.status_out = node.publisher(SAFETY_STATUS)
        self.speed = 0.0
        self.steering = 0.0
        self.fresh_at: float | None = None
        """Monotonic time of the last scan whose stamp advanced."""
        self.stamp = 0.0
        self.seq = 0

    def on_drive(self, cmd: DriveCommand) -> None:
        self.speed, self.steering = cmd.speed, cmd.steering_angle

    def on_scan(self, scan: LaserScan) -> None:
        if scan.stamp > self.stamp or self.fresh_at is None:
            self.fresh_at = time.monotonic()
        self.stamp, self.seq = scan.stamp, scan.seq
        status, command = self.core.judge(scan, self.speed, self.node.params, self.steering)
        self.status_out.put(status)
        if command is not None:
            self.stop_out.put(command)

    def watchdog(self) -> None:
        if self.fresh_at is None:
            return
        silent = time.monotonic() - self.fresh_at
        if silent > self.node.params.scan_timeout:
            reason = f"no fresh scan for {silent:.2f} s"
            self.stop_out.put(DriveCommand(stamp=self.stamp, seq=0, source="safety", speed=0.0, steering_angle=self.core.stop_steering))
            self.status_out.put(SafetyStatus(stamp=self.stamp, stop=True, reason=reason, rule="scan_timeout",
                                             method=self.node.params.method, speed_limit=0.0))


def build(settings: ZenohSettings) -> Node:
    node = Node("safety", settings, SafetyParams())
    shell = SafetyShell(node)
    node.subscribe(SCAN, shell.on_scan)
    node.subscribe(DRIVE_OUT, shell.on_drive)
    node.every(0.05, shell.watchdog)
    node.shell = shell
    return node
