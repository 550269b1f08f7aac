"""How the car stops: one model used by the safety rules, the speed governor, the parameter
bounds and ``wallfollow bench safety``.

An obstacle that appears just after a scan is seen one scan period later; that scan needs
``sensor_latency`` to reach the stack, the stop command then needs ``processing`` to leave the
stack and ``latency`` to reach the actuators; only then does the car brake at ``decel``. Until then
it keeps its speed. So from speed v it travels

    d(v) = v * (scan_period + sensor_latency + processing + latency) + v^2 / (2 decel) + margin

before it stands still, measured from the front bumper. The safety rules stop the car when
anything in its driven corridor is nearer than d(v) ahead of the bumper, and the governor keeps
autonomy's speed at or below the speed whose d(v) fits in what the sensor can see ahead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from schemas import car

MARGIN_OVER_ACCURACY_M = 0.01
"""Clearance kept beyond the sensor's range accuracy once stopped, m."""


LIDAR_LATENCY_MAX_S = 0.1
"""The longest scan delivery delay the stack is told of, s: four scans of a 40 Hz LiDAR."""
RANGE_ACCURACY_MIN_M = 0.01
"""The best range accuracy safety may be told its LiDAR has, m: below it the stopping margin would
rest on a sensor better than any 2D LiDAR sold for these cars."""


def range_accuracy(datasheet: float, noise_std: float) -> float:
    """A LiDAR's range accuracy class, +- m: its datasheet's, or 2 sigma of its Gaussian range
    noise (95 % of readings within it, the datasheet convention), whichever is larger, and never
    below ``RANGE_ACCURACY_MIN_M``."""
    return max(datasheet, 2.0 * noise_std, RANGE_ACCURACY_MIN_M)


@dataclass(frozen=True)
class StoppingEnvelope:
    decel: float = car.MAX_DECEL_MPS2
    """Braking deceleration relied on, m/s^2."""
    latency: float = car.COMMAND_LATENCY_S
    """Command leaves the stack -> actuators act, s."""
    scan_period: float = 1.0 / 40.0
    """Worst-case age of what the sensor shows, s (one scan period of the UST-10LX)."""
    sensor_latency: float = 0.0
    """A scan's stamp -> the scan at the stack (the LiDAR's driver and link), s."""
    processing: float = 0.01
    """Scan -> stop command out of the mux, s (the stack's p99 with room to spare)."""
    margin: float = car.LIDAR_ACCURACY_M + MARGIN_OVER_ACCURACY_M
    """Clearance planned between the bumper and the obstacle once stopped, m: the LiDAR's range
    accuracy (the obstacle may be that much nearer than measured) plus a centimetre
    (``for_sensor``; 0.05 for the UST-10LX's +-40 mm)."""

    def for_sensor(self, accuracy: float, latency: float) -> "StoppingEnvelope":
        """This envelope for a LiDAR whose ranges are right within +-``accuracy`` m and whose scans
        reach the stack ``latency`` s after their stamp."""
        margin = accuracy + MARGIN_OVER_ACCURACY_M
        if margin == self.margin and latency == self.sensor_latency:
            return self
        return replace(self, margin=margin, sensor_latency=latency)

    @property
    def reaction_time(self) -> float:
        """Seconds at full speed before braking starts."""
        return self.scan_period + self.sensor_latency + self.processing + self.latency

    def stopping_distance(self, speed: float) -> float:
        """Bumper travel from |speed| (m/s) to standstill, plus the margin, m."""
        v = abs(speed)
        return v * self.reaction_time + v * v / (2.0 * self.decel) + self.margin

    def reach_needed(self, speed: float) -> float:
        """Free distance ahead of the LiDAR the car needs to stop from ``speed``, m."""
        return car.LIDAR_TO_FRONT_M + self.stopping_distance(speed)

    def max_speed(self, reach: float) -> float:
        """The largest speed (m/s, <= the car's maximum) that stops within ``reach`` metres of free
        space ahead of the LiDAR: the root of v^2/(2a) + v t + (margin + bumper - reach) = 0."""
        free = reach - car.LIDAR_TO_FRONT_M - self.margin
        if not free > 0.0:
            return 0.0
        t, a = self.reaction_time, self.decel
        v = a * (-t + math.sqrt(t * t + 2.0 * free / a))
        return min(v, car.MAX_SPEED_MPS)

    def ideal_speed(self, reach: float) -> float:
        """A perfect stop (no delay, no margin) from ``reach``: the bench's yardstick, m/s."""
        free = reach - car.LIDAR_TO_FRONT_M
        return min(math.sqrt(2.0 * self.decel * free), car.MAX_SPEED_MPS) if free > 0.0 else 0.0


ENVELOPE = StoppingEnvelope()
"""The car's envelope with its default sensor (UST-10LX at 40 Hz)."""


SMALLEST_OBSTACLE_M = 0.02
"""The thinnest obstacle the stack promises to stop for: a 2 cm chair leg."""


def detection_range(angle_increment: float, points: int, width: float = SMALLEST_OBSTACLE_M) -> float:
    """Range (m) within which an obstacle ``width`` across is hit by at least ``points`` beams of a
    LiDAR with this angular step: k beams are sure to hit it while k * step * range <= width. Beyond
    it a stop rule that needs ``points`` returns may not see the obstacle at all."""
    step = abs(angle_increment)
    if step <= 0.0:
        return 0.0
    return width / (max(points, 1) * step)
