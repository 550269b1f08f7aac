"""Recovery service: odometry, scans and safety's status in, ``drive/recovery`` and ``recovery/state`` out.

It answers every safety status (one per scan) with a RecoveryState, plus a drive command while it
backs out of a hold (services/recovery/core.py). The mux gives the command its ``recovery`` input,
above safety's stop, and lets only a reverse through it (services/mux/arbiter.py ``recovery_rule``).

**Which odometry answers a status**: the newest whose stamp is not after the status's (the scan's
time). The simulator stamps a scan's odometry with the scan's own stamp and publishes it right after
the scan, but across processes safety's status can still arrive first; so a status newer than every
odometry received waits for the next odometry (at most ``ODOM_WAIT_S`` of wall clock, then it is
answered with what there is). That is the odometry the in-process control path passes with each
scan, so the lockstep runs agree. A bridge without odometry (replay) never makes it wait: with no
odometry ever received, statuses are answered at once ("no odometry").

**Which scan**: the one with the status's stamp (the scan safety judged), kept from the scans
received; it grows the ground seen free that a turn round plans on. A status whose scan has not
arrived waits for it like for its odometry (scans come straight from the bridge, the status by way
of safety, so that is rare).
"""

from __future__ import annotations

import time
from collections import deque

from schemas.messages import LaserScan, Odometry, SafetyStatus
from schemas.params import RecoveryParams
from schemas.topics import DRIVE_RECOVERY, ODOM, RECOVERY_STATE, SAFETY_STATUS, SCAN
from services.recovery.core import RecoveryCore
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings

ODOM_WAIT_S = 0.05
"""Longest wait (s, wall clock) of a status for the odometry and the scan it goes with."""
ODOM_KEEP = 16
"""Odometry samples kept for matching (0.4 s at 40 Hz)."""
SCANS_KEEP = 4
"""Scans kept for matching (0.1 s at 40 Hz)."""


class RecoveryShell:
    """The service's state: the core, the recent odometry, a status waiting for its odometry."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.core = RecoveryCore()
        self.drive_out = node.publisher(DRIVE_RECOVERY)
        self.state_out = node.publisher(RECOVERY_STATE)
        self.odoms: deque[Odometry] = deque(maxlen=ODOM_KEEP)
        """The latest odometry samples, in arrival order."""
        self.scans: deque[LaserScan] = deque(maxlen=SCANS_KEEP)
        """The latest scans, in arrival order."""
        self.pending: tuple[SafetyStatus, float] | None = None
        """A status newer than every odometry, and when it arrived (monotonic s)."""
        self.mode = "idle"
        """The mode of the last state sent (a change is logged; a give-up is health's last_error)."""

    @property
    def odom(self) -> Odometry | None:
        return self.odoms[-1] if self.odoms else None

    def odom_for(self, stamp: float) -> Odometry | None:
        """The newest odometry not after ``stamp`` (else the oldest kept; None without any)."""
        before = [o for o in self.odoms if o.stamp <= stamp]
        if before:
            return max(before, key=lambda o: o.stamp)
        return self.odoms[0] if self.odoms else None

    def on_odom(self, odom: Odometry) -> None:
        if self.odoms and odom.stamp < self.odoms[-1].stamp:
            self.odoms.clear()  # the clock went back (the simulator restarted)
        self.odoms.append(odom)
        if self.pending is not None and self.ready(self.pending[0]):
            self.flush()

    def scan_for(self, stamp: float) -> LaserScan | None:
        """The scan taken at ``stamp`` (None: not received)."""
        return next((scan for scan in reversed(self.scans) if scan.stamp == stamp), None)

    def on_scan(self, scan: LaserScan) -> None:
        if self.scans and scan.stamp < self.scans[-1].stamp:
            self.scans.clear()
        self.scans.append(scan)
        if self.pending is not None and self.ready(self.pending[0]):
            self.flush()

    def ready(self, status: SafetyStatus) -> bool:
        """Whether the odometry and the scan of ``status`` are in (or never come: none ever seen)."""
        odom_in = not self.odoms or self.odoms[-1].stamp >= status.stamp
        scan_in = not self.scans or self.scans[-1].stamp >= status.stamp
        return odom_in and scan_in

    def on_status(self, status: SafetyStatus) -> None:
        if self.pending is not None:
            self.flush()  # a newer status: the older one goes out with what there is
        if not self.ready(status):
            self.pending = (status, time.monotonic())
            return
        self.answer(status)

    def flush(self) -> None:
        status, _ = self.pending
        self.pending = None
        self.answer(status)

    def watchdog(self) -> None:
        """A status that waited ``ODOM_WAIT_S`` for its odometry goes out with what there is."""
        if self.pending is not None and time.monotonic() - self.pending[1] >= ODOM_WAIT_S:
            self.flush()

    def answer(self, status: SafetyStatus) -> None:
        state, command = self.core.update(status, self.odom_for(status.stamp), self.node.params, self.scan_for(status.stamp))
        if command is not None:
            self.drive_out.put(command)
        self.state_out.put(state)
        if state.mode != self.mode:
            self.mode = state.mode
            if state.mode == "gave_up":
                self.node.error(f"recovery gave up: {state.reason}")
            else:
                self.node.log(f"{state.mode}: {state.reason}")


def build(settings: ZenohSettings) -> Node:
    node = Node("recovery", settings, RecoveryParams())
    shell = RecoveryShell(node)
    node.subscribe(ODOM, shell.on_odom, latest=False)  # every sample: the one matching a status must not be skipped
    node.subscribe(SCAN, shell.on_scan, latest=False)  # every scan: the one a status judged must not be skipped
    node.subscribe(SAFETY_STATUS, shell.on_status)
    node.every(0.01, shell.watchdog)
    node.shell = shell
    return node
