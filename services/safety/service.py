"""Safety service: reads raw scans (not perception), so it stops the car even when perception is
slow or dead. Publishes SafetyStatus for every scan and a zero-speed command at the safety priority
while a stop holds or while no scan has arrived for ``scan_timeout``. The speed and steering that
the box and the TTC rule use are the mux's output (what the car is actually told to do)."""

import time

from schemas.messages import DriveCommand, LaserScan, SafetyStatus
from schemas.params import SafetyParams
from schemas.topics import DRIVE_OUT, DRIVE_SAFETY, SAFETY_STATUS, SCAN
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings
from services.safety.bounded_box import BoundedBoxSafety


def build(settings: ZenohSettings) -> Node:
    node = Node("safety", settings, SafetyParams())
    core = BoundedBoxSafety()
    stop_out = node.publisher(DRIVE_SAFETY)
    status_out = node.publisher(SAFETY_STATUS)
    state = {"speed": 0.0, "steering": 0.0, "last_scan": None, "stamp": 0.0, "seq": 0}

    def on_drive(cmd: DriveCommand) -> None:
        state["speed"] = cmd.speed
        state["steering"] = cmd.steering_angle

    def on_scan(scan: LaserScan) -> None:
        state.update(last_scan=time.monotonic(), stamp=scan.stamp, seq=scan.seq)
        status = core.update(scan, state["speed"], node.params, state["steering"])
        status_out.put(status)
        if status.stop:
            # Brake on the arc the car is already driving: snapping the wheels straight in a turn
            # would aim it at the wall it is turning away from.
            stop_out.put(DriveCommand(stamp=scan.stamp, seq=scan.seq, source="safety", speed=0.0, steering_angle=state["steering"]))

    def watchdog() -> None:
        last = state["last_scan"]
        if last is not None and time.monotonic() - last > node.params.scan_timeout:
            reason = f"no scan for {time.monotonic() - last:.2f} s"
            stop_out.put(DriveCommand(stamp=state["stamp"], seq=0, source="safety", speed=0.0))
            status_out.put(SafetyStatus(stamp=state["stamp"], stop=True, reason=reason, rule="scan_timeout", method=node.params.method))

    node.subscribe(SCAN, on_scan)
    node.subscribe(DRIVE_OUT, on_drive)
    node.every(0.05, watchdog)
    return node
