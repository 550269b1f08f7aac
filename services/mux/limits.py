"""The car's limits applied to a drive command at the last hops: the mux, and again the car bridge.

Pure code over ``schemas.car`` (the one place the limits are written):

- ``|speed| <= MAX_SPEED_MPS`` and ``|steering| <= MAX_STEERING_RAD``;
- speeding up is limited to ``MAX_ACCEL_MPS2`` and a steering change to
  ``MAX_STEERING_RATE_RADPS``, relative to the previous output on the caller's clock; slowing down
  is never limited: a stop goes out at once (a reversal is a stop, then speeding up from zero);
- ``acceleration`` and ``steering_angle_velocity`` stay within the car's acceleration and steering
  rate; ``jerk`` (the car has none we rely on) goes out as 0, the message's "no limit";
- a non-finite value (not possible through the codec, checked anyway) becomes zero speed and the
  previous steering.

``govern`` is the speed governor's cap (``SafetyStatus.speed_limit``) on autonomy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas import car
from schemas.messages import DriveCommand, SafetyStatus

MAX_DT_S = 1.0
"""A gap between two outputs counts as at most this long (the slowest lidar_rate is 1 Hz); a huge
stamp jump cannot open the rate limits wide."""


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


def limit(command: DriveCommand, prev_speed: float, prev_steering: float, dt: float, slack: float = 0.0) -> DriveCommand:
    """``command`` within the car's limits, given the previous output and ``dt`` seconds since it
    (``slack`` seconds are added to ``dt`` for the rate limits: jitter allowed at a second hop)."""
    dt = _clip(dt, 0.0, MAX_DT_S) if math.isfinite(dt) else 0.0
    span = dt + max(slack, 0.0)
    if not math.isfinite(prev_speed):
        prev_speed = 0.0
    if not math.isfinite(prev_steering):
        prev_steering = 0.0
    speed = command.speed if math.isfinite(command.speed) else 0.0
    speed = _clip(speed, -car.MAX_SPEED_MPS, car.MAX_SPEED_MPS)
    base = abs(prev_speed) if prev_speed * speed > 0.0 else 0.0  # same direction: speeding up from there
    allowed = base + car.MAX_ACCEL_MPS2 * span
    if abs(speed) > allowed:
        speed = math.copysign(min(allowed, car.MAX_SPEED_MPS), speed)
    steering = command.steering_angle if math.isfinite(command.steering_angle) else prev_steering
    step = car.MAX_STEERING_RATE_RADPS * span
    steering = _clip(steering, prev_steering - step, prev_steering + step)
    steering = _clip(steering, -car.MAX_STEERING_RAD, car.MAX_STEERING_RAD)
    accel = command.acceleration if math.isfinite(command.acceleration) else 0.0
    accel = _clip(accel, -max(car.MAX_ACCEL_MPS2, car.MAX_DECEL_MPS2), max(car.MAX_ACCEL_MPS2, car.MAX_DECEL_MPS2))
    sav = command.steering_angle_velocity if math.isfinite(command.steering_angle_velocity) else 0.0
    sav = _clip(sav, -car.MAX_STEERING_RATE_RADPS, car.MAX_STEERING_RATE_RADPS)
    values = {"speed": speed, "steering_angle": steering, "acceleration": accel, "jerk": 0.0, "steering_angle_velocity": sav}
    if all(getattr(command, k) == v for k, v in values.items()):
        return command
    return command.model_copy(update=values)


def changed(a: DriveCommand, b: DriveCommand) -> bool:
    """True when ``limit`` (or ``govern``) changed a value of ``a`` into ``b``."""
    return any(getattr(a, k) != getattr(b, k) for k in ("speed", "steering_angle", "acceleration", "jerk", "steering_angle_velocity"))


@dataclass
class Limiter:
    """``limit`` with its memory: the previous output and when it went out (the caller's clock:
    monotonic seconds in real time, the data clock in lockstep). It starts from standstill with
    straight wheels, so after a restart nothing speeds up faster than the car could."""

    slack: float = 0.0
    speed: float = 0.0
    steering: float = 0.0
    clock: float | None = None
    clamped: int = 0
    """Commands whose values were changed."""

    def reset(self) -> None:
        self.speed, self.steering, self.clock = 0.0, 0.0, None

    def apply(self, command: DriveCommand, clock: float) -> DriveCommand:
        if self.clock is not None and clock < self.clock:
            self.reset()  # the clock went back (the simulator restarted its run): from standstill
        dt = 0.0 if self.clock is None else clock - self.clock
        out = limit(command, self.speed, self.steering, dt, self.slack)
        if out is not command:
            self.clamped += 1
        self.speed, self.steering, self.clock = out.speed, out.steering_angle, clock
        return out


def speed_cap(status: SafetyStatus | None) -> float | None:
    """The cap a safety status puts on autonomy's speed, m/s (``speed_limit``, 0 with a stop on a
    blind or stale scan), or None without a status. A NaN cap is 0."""
    if status is None:
        return None
    limit_ = status.speed_limit
    if math.isnan(limit_):
        return 0.0
    return max(limit_, 0.0)


def govern(command: DriveCommand, cap: float | None) -> DriveCommand:
    """``command`` with ``|speed| <= cap`` (the same command when it is within, or no cap)."""
    if cap is None or abs(command.speed) <= cap:
        return command
    return command.model_copy(update={"speed": math.copysign(cap, command.speed)})
