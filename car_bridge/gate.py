"""The car bridge's own safety duty, as a pure core: what to send the car, and when.

``CommandWatchdog``: the car's own mux drops an input after 0.2 s, so we send at least ``rate``
times a second; when the stack's mux has been silent for ``timeout`` (receive time, monotonic:
liveness is about the link) the car gets zero speed and straight wheels instead of the last command.

``OutputGuard`` is the last check before the car: every message, the mux's and our own zero-speed
ones, is held within the car's limits again (services/mux/limits.py, on the bridge's monotonic
clock, with ``BRIDGE_JITTER_S`` of slack for the rate limits so the mux's own ramp passes
unchanged), and carries a stamp ROS can represent: builtin_interfaces/Time.sec is an int32, so a
stamp that is not finite, negative or at 2^31 s or later is replaced by the newest valid one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from schemas.messages import DriveCommand
from services.mux.limits import Limiter

ROS_STAMP_END_S = float(2**31 - 1)
"""Stamps must be below this, s: builtin_interfaces/Time.sec is an int32 (and the nanoseconds may
round up into one more second)."""
BRIDGE_JITTER_S = 0.02
"""Slack added to the time between two messages for the bridge's rate limits (one mux period)."""


def valid_stamp(stamp: float) -> bool:
    return math.isfinite(stamp) and 0.0 <= stamp < ROS_STAMP_END_S


@dataclass
class CommandWatchdog:
    """The mux's latest command, re-sent at least ``rate`` times a second (Hz) while it is younger
    than ``timeout`` (s, receive time); after that, zero speed and straight wheels. Not a gate that
    waits for inputs (that is services/runtime/lockstep.py's ``LockstepGate``): it only decides
    what the car gets when."""

    timeout: float = 0.25
    """s without a mux command after which the car gets zero speed."""
    rate: float = 20.0
    """Hz: the least rate of messages to the car (its own mux drops an input after 0.2 s)."""
    command: DriveCommand | None = None
    received: float = -1e18
    """Monotonic s when ``command`` arrived."""
    sent: float = -1e18
    """Monotonic s of the last message to the car."""
    last_stamp: float = 0.0
    """Newest data-clock stamp seen (scans or commands): stamps the zero command."""

    def offer(self, command: DriveCommand, now: float) -> None:
        self.command, self.received = command, now
        self.saw_stamp(command.stamp)

    def saw_stamp(self, stamp: float) -> None:
        if valid_stamp(stamp):  # one absurd stamp must not become every later zero command's
            self.last_stamp = max(self.last_stamp, stamp)

    def live(self, now: float) -> bool:
        return self.command is not None and now - self.received <= self.timeout

    def due(self, now: float) -> bool:
        """A keep-alive is due: nothing sent for one period."""
        return now - self.sent >= 1.0 / self.rate - 1e-4

    def output(self, now: float) -> DriveCommand:
        """The command to send now, and note that it was sent."""
        self.sent = now
        if self.live(now):
            return self.command
        return DriveCommand(stamp=self.last_stamp, seq=0, source="car_bridge_timeout", speed=0.0, steering_angle=0.0)


@dataclass
class OutputGuard:
    """Every message to the car passes here: limits again, and a stamp ROS can hold."""

    limiter: Limiter = field(default_factory=lambda: Limiter(slack=BRIDGE_JITTER_S))
    last_stamp: float = 0.0
    clamped: int = 0
    """Messages whose values or stamp were changed."""

    def apply(self, command: DriveCommand, now: float) -> DriveCommand:
        out = self.limiter.apply(command, now)
        if not valid_stamp(out.stamp):
            out = out.model_copy(update={"stamp": self.last_stamp})
        self.last_stamp = out.stamp
        if out is not command:
            self.clamped += 1
        return out
