"""The car bridge's own safety duty, as a pure core: what to send the car, and when.

The car's own mux drops an input after 0.2 s, so we send at least ``rate`` times a second; when the
stack's mux has been silent for ``timeout`` (receive time, monotonic: liveness is about the link) the
car gets zero speed and straight wheels instead of the last command.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.messages import DriveCommand


@dataclass
class DriveGate:
    timeout: float = 0.25
    rate: float = 20.0
    command: DriveCommand | None = None
    received: float = -1e18
    sent: float = -1e18
    last_stamp: float = 0.0
    """Newest data-clock stamp seen (scans or commands): stamps the zero command."""

    def offer(self, command: DriveCommand, now: float) -> None:
        self.command, self.received = command, now
        self.last_stamp = max(self.last_stamp, command.stamp)

    def saw_stamp(self, stamp: float) -> None:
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
