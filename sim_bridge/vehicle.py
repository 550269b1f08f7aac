"""Kinematic bicycle about the rear axle, integrated exactly along circular arcs."""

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
    max_accel: float = math.inf
    """m/s^2; the evaluation uses 3.5."""
    max_steering_rate: float = math.inf
    """rad/s."""


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def step(state: VehicleState, speed_cmd: float, steering_cmd: float, dt: float, limits: VehicleLimits) -> VehicleState:
    """Advance ``dt`` seconds: the speed and steering move toward the (clipped) commands within
    the rate limits, then the rear axle follows the arc of radius wheelbase / tan(steering)."""
    target_speed = min(max(speed_cmd, -limits.max_speed), limits.max_speed)
    target_steer = min(max(steering_cmd, -limits.max_steering), limits.max_steering)
    dv = limits.max_accel * dt
    speed = min(max(target_speed, state.speed - dv), state.speed + dv)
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
