"""Pieces every control law shares: a stamp-clocked PID term, steering limits, the state message.

Time comes only from message stamps: a duplicate or out-of-order stamp gives no derivative and no
integration that cycle, so replaying or lockstepping the same scans gives the same commands.
"""

from __future__ import annotations

import math

from schemas import car
from schemas.messages import ControllerState, DriveCommand, Walls
from schemas.params import ControllerParams


class PID:
    """PID on one error signal; derivative and integral on the scan clock, integral clamped."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._prev_error: float | None = None
        self._prev_stamp: float | None = None
        self.integral = 0.0

    def step(self, error: float, stamp: float, kp: float, ki: float, kd: float, integral_limit: float) -> float:
        dt = None if self._prev_stamp is None else stamp - self._prev_stamp
        if dt is not None and (dt <= 0.0 or dt > 0.5):
            dt = None  # duplicate, out of order, or a long gap: no derivative, no integration
        rate = 0.0 if dt is None or self._prev_error is None else (error - self._prev_error) / dt
        if dt is not None and ki > 0.0:
            self.integral += error * dt
            bound = integral_limit / ki
            self.integral = max(-bound, min(bound, self.integral))
        self._prev_error, self._prev_stamp = error, stamp
        return kp * error + ki * self.integral + kd * rate


def away_sign(side: str) -> float:
    """Steering sign that moves the car away from the followed wall (REP 103: left is +)."""
    return -1.0 if side == "left" else 1.0


def clip_steering(steering: float, p: ControllerParams) -> float:
    return max(-p.max_steering, min(p.max_steering, steering))


def r_turn(p: ControllerParams) -> float:
    return car.turning_radius(p.wheelbase, p.max_steering)


def outputs(
    name: str, walls: Walls, p: ControllerParams, mode: str, steering: float, *, speed: float | None = None,
    distance_error: float = 0.0, angle_error: float = 0.0, target: tuple[float, float] | None = None,
) -> tuple[DriveCommand, ControllerState]:
    """The autonomy command and the ControllerState of one cycle."""
    steering = clip_steering(steering, p)
    v = p.speed if speed is None else speed
    command = DriveCommand(stamp=walls.stamp, seq=walls.seq, source="autonomy", speed=v, steering_angle=steering)
    tx, ty = target if target is not None else (math.nan, math.nan)
    state = ControllerState(
        stamp=walls.stamp, seq=walls.seq, controller=name, mode=mode, side=p.side,
        desired_distance=p.desired_distance, distance_error=distance_error, angle_error=angle_error,
        steering_angle=steering, speed=v, target_x=tx, target_y=ty,
    )
    return command, state
