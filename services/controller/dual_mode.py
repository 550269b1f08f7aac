"""The report's dual-mode controller (section 2.3) with its hard-turn corner rule (section 2.6).

Far from the target distance (|error| > mode_threshold, the report's 0.1 m) it steers on the
distance error with aggressive gains; near it, it only keeps the car parallel to the wall (error =
the fitted wall's angle to the car). Each mode has its own PID gains (the report used PD: the
integral gains default to 0); the mode not in use is reset so a switch starts clean. When the
front wall is nearer than R_turn + d_t it turns at full lock away from the followed wall, and keeps
turning until the front is clear again (R_turn + d_t plus a hysteresis, so it does not chatter at
the threshold). With no wall on the followed side it curves toward that side at half lock
(the report's behaviour, including its spiralling in open space).
"""

from __future__ import annotations

from schemas.messages import ControllerState, DriveCommand, Walls
from schemas.params import ControllerParams
from services.controller.common import PID, away_sign, outputs, r_turn

CORNER_HYSTERESIS_M = 0.3
"""The hard turn ends when the front is this much farther than where it started."""


class DualModeController:
    name = "dual_mode"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.distance_pid = PID()
        self.angle_pid = PID()
        self.cornering = False

    def update(self, walls: Walls, p: ControllerParams) -> tuple[DriveCommand, ControllerState]:
        away = away_sign(p.side)
        wall = walls.followed(p.side)
        start = r_turn(p) + p.desired_distance
        if p.corner_turn and (walls.front_distance < start or (self.cornering and walls.front_distance < start + CORNER_HYSTERESIS_M)):
            self.cornering = True
            self.distance_pid.reset()
            self.angle_pid.reset()
            return outputs(self.name, walls, p, "corner", away * p.max_steering)
        self.cornering = False
        if wall is None:
            self.distance_pid.reset()
            self.angle_pid.reset()
            return outputs(self.name, walls, p, "seek", -away * 0.5 * p.max_steering)
        distance_error = p.desired_distance - wall.distance  # > 0: too close
        angle_error = wall.angle
        if abs(distance_error) > p.mode_threshold:
            self.angle_pid.reset()
            steering = away * self.distance_pid.step(distance_error, walls.stamp, p.distance_kp, p.distance_ki, p.distance_kd, p.integral_limit)
            mode = "distance"
        else:
            self.distance_pid.reset()
            steering = self.angle_pid.step(angle_error, walls.stamp, p.angle_kp, p.angle_ki, p.angle_kd, p.integral_limit)
            mode = "angle"
        return outputs(self.name, walls, p, mode, steering, distance_error=distance_error, angle_error=angle_error)

