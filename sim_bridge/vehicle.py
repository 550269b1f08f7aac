"""Kinematic bicycle about the rear axle, integrated exactly along circular arcs.

The actuators are those of ``schemas.car`` by default: speed and steering clipped to the car's
limits, speed changing at most ``max_accel`` when its magnitude grows and ``max_decel`` when it
shrinks (braking), steering at most ``max_steering_rate``. ``IDEAL`` is the instant car, for tests of
geometry only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas import car


@dataclass
class VehicleState:
    x: float
    y: float
    yaw: float
    speed: float = 0.0
    steering: float = 0.0


@dataclass(frozen=True)
class VehicleLimits:
    wheelbase: float = car.WHEELBASE_M
    max_steering: float = car.MAX_STEERING_RAD
    max_speed: float = car.MAX_SPEED_MPS
    max_accel: float = car.MAX_ACCEL_MPS2
    """m/s^2 while |speed| grows (the drive train)."""
    max_decel: float = car.MAX_DECEL_MPS2
    """m/s^2 while |speed| shrinks (braking); a reversal brakes to 0 first, then accelerates."""
    max_steering_rate: float = car.MAX_STEERING_RATE_RADPS
    """rad/s."""


IDEAL = VehicleLimits(max_accel=math.inf, max_decel=math.inf, max_steering_rate=math.inf)
"""Speed and steering jump to the (clipped) command at once."""


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def clip_command(speed_cmd: float, steering_cmd: float, limits: VehicleLimits) -> tuple[float, float]:
    """The command the actuators can follow: clipped to the limits; NaN counts as 0."""
    speed = min(max(speed_cmd, -limits.max_speed), limits.max_speed) if speed_cmd == speed_cmd else 0.0
    steer = min(max(steering_cmd, -limits.max_steering), limits.max_steering) if steering_cmd == steering_cmd else 0.0
    return speed, steer


def approach_speed(v: float, target: float, dt: float, limits: VehicleLimits) -> float:
    """Speed after ``dt`` seconds of moving from ``v`` toward ``target``: braking at ``max_decel``
    while |speed| shrinks (down to ``target`` if it has v's sign, else to 0), then accelerating at
    ``max_accel``. With equal limits this is v moved toward target by at most max_accel * dt."""
    if v == target:
        return v
    if (v > 0.0 and target < v) or (v < 0.0 and target > v):  # braking first
        stop_at = target if target * v > 0.0 else 0.0
        dv = limits.max_decel * dt
        if abs(v - stop_at) > dv:
            return v - math.copysign(dv, v)
        dt -= abs(v - stop_at) / limits.max_decel if math.isfinite(limits.max_decel) else 0.0
        v = stop_at
        if v == target or dt <= 0.0:
            return v
    dv = limits.max_accel * dt
    return min(max(target, v - dv), v + dv)


def step(state: VehicleState, speed_cmd: float, steering_cmd: float, dt: float, limits: VehicleLimits) -> VehicleState:
    """Advance ``dt`` seconds: the speed and steering move toward the (clipped) commands within
    the rate limits, then the rear axle follows the arc of radius wheelbase / tan(steering)."""
    target_speed, target_steer = clip_command(speed_cmd, steering_cmd, limits)
    speed = approach_speed(state.speed, target_speed, dt, limits)
    ds = limits.max_steering_rate * dt
    steering = min(max(target_steer, state.steering - ds), state.steering + ds)
    distance = speed * dt
    curvature = math.tan(steering) / limits.wheelbase
    if abs(curvature * distance) < 1e-9:
        x = state.x + distance * math.cos(state.yaw)
        y = state.y + distance * math.sin(state.yaw)
        yaw = state.yaw + curvature * distance
    else:
        yaw = state.yaw + curvature * distance
        x = state.x + (math.sin(yaw) - math.sin(state.yaw)) / curvature
        y = state.y - (math.cos(yaw) - math.cos(state.yaw)) / curvature
    return VehicleState(x=x, y=y, yaw=wrap_angle(yaw), speed=speed, steering=steering)
