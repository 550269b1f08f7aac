"""The report's dual-mode PD controller (section 2.3) with its hard-turn corner rule (section 2.6).

Far from the target distance (|error| > mode_threshold) it steers on the distance error with
aggressive gains; near it, it only keeps the car parallel to the wall (error = the fitted wall's
angle to the car). When the front wall is nearer than R_turn + d_t it turns at full lock away from
the followed wall until no front wall is seen. Derivatives use scan stamps, never the wall clock.
"""

from __future__ import annotations

import math

from schemas import car
from schemas.messages import ControllerState, DriveCommand, Walls
from schemas.params import ControllerParams


class DualModeController:
    name = "dual_mode"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._prev_stamp: float | None = None
        self._prev_distance_error = 0.0
        self._prev_angle_error = 0.0

    def update(self, walls: Walls, p: ControllerParams) -> tuple[DriveCommand, ControllerState]:
        away = -1.0 if p.side == "left" else 1.0  # steering sign that moves away from the wall
        dt = None if self._prev_stamp is None else walls.stamp - self._prev_stamp
        if dt is not None and dt <= 0:
            dt = None  # duplicate or out-of-order stamp: no derivative this cycle
        wall = walls.followed(p.side)
        r_turn = car.turning_radius(p.wheelbase, p.max_steering)
        distance_error = angle_error = 0.0
        if p.corner_turn and walls.front_distance < r_turn + p.desired_distance:
            mode, steering = "corner", away * p.max_steering
        elif wall is None:
            mode, steering = "seek", -away * 0.5 * p.max_steering
        else:
            distance_error = p.desired_distance - wall.distance  # > 0: too close
            angle_error = wall.angle
            if abs(distance_error) > p.mode_threshold:
                mode = "distance"
                rate = 0.0 if dt is None else (distance_error - self._prev_distance_error) / dt
                steering = away * (p.distance_kp * distance_error + p.distance_kd * rate)
            else:
                mode = "angle"
                rate = 0.0 if dt is None else (angle_error - self._prev_angle_error) / dt
                steering = p.angle_kp * angle_error + p.angle_kd * rate
            self._prev_distance_error, self._prev_angle_error = distance_error, angle_error
        steering = max(-p.max_steering, min(p.max_steering, steering))
        self._prev_stamp = walls.stamp
        command = DriveCommand(stamp=walls.stamp, seq=walls.seq, source="autonomy", speed=p.speed, steering_angle=steering)
        state = ControllerState(
            stamp=walls.stamp, seq=walls.seq, controller=self.name, mode=mode, side=p.side,
            desired_distance=p.desired_distance, distance_error=distance_error, angle_error=angle_error,
            steering_angle=steering, speed=p.speed,
        )
        return command, state


CONTROLLERS = {"dual_mode": DualModeController}


def make_controller(name: str) -> DualModeController:
    return CONTROLLERS[name]()
