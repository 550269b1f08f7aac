"""The report's first controller (section 2.2): PID on the side-wall distance, plus a look-ahead.

A corner is declared when the way ahead is nearer than d = k * sqrt(v) (the report's eq. 1,
k = 1.5); the car then turns at full lock away from the followed wall. The report averaged the 5
nearest forward LiDAR beams; the controller sees Walls, whose ``front_distance`` is the nearest
return straight ahead within the car's width, the same quantity up to the averaging (taking the
nearest instead of the mean of five makes it trigger a few centimetres earlier). No wall on the
followed side: curve toward it at half lock, as the report did.
"""

from __future__ import annotations

import math

from schemas.messages import ControllerState, DriveCommand, Walls
from schemas.params import ControllerParams
from services.controller.common import PID, away_sign, outputs


class LookaheadPIDController:
    name = "lookahead_pid"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.pid = PID()

    def update(self, walls: Walls, p: ControllerParams) -> tuple[DriveCommand, ControllerState]:
        away = away_sign(p.side)
        threshold = p.lookahead_k * math.sqrt(max(p.speed, 0.0))
        if walls.front_distance < threshold:
            self.pid.reset()
            return outputs(self.name, walls, p, "corner", away * p.max_steering)
        wall = walls.followed(p.side)
        if wall is None:
            self.pid.reset()
            return outputs(self.name, walls, p, "seek", -away * 0.5 * p.max_steering)
        error = p.desired_distance - wall.distance  # > 0: too close
        steering = away * self.pid.step(error, walls.stamp, p.pid_kp, p.pid_ki, p.pid_kd, p.integral_limit)
        return outputs(self.name, walls, p, "pid", steering, distance_error=error, angle_error=wall.angle)
