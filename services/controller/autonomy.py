"""The controller's core as every runner uses it (the service, the in-process run, the tests):
the selected law, behind two rules no law may skip.

- A **blind** scan (``Walls.blind``: too few beams ahead carry a measurement) gets zero speed and
  straight wheels, not the law's "open space" answer: without a measurement the car cannot tell
  open space from a wall it cannot see.
- **steering rate**: the command's steering moves at most ``MAX_STEERING_RATE_RADPS`` (the car's
  servo) times the time since the last command (scan stamps), so no law asks the wheels for a jump
  they cannot make, and a one-scan glitch in the walls moves the wheels by at most that much.
- **walls_timeout**: when the walls' stamps jump by more than ``walls_timeout`` (perception
  stalled or scans were lost), the law's memory (derivative, integral, held corners) describes a
  world that is gone, so the law starts afresh instead of differentiating across the gap.
"""

from __future__ import annotations

from schemas import car
from schemas.messages import ControllerState, DriveCommand, Walls
from schemas.params import ControllerParams
from services.controller.laws import ControlLaw, make_controller


class Autonomy:
    def __init__(self, p: ControllerParams) -> None:
        self.law: ControlLaw = make_controller(p.controller)
        self._law_key = (p.controller, p.side)
        self._last_stamp: float | None = None
        self._last_steering = 0.0
        self.resets = 0
        """Times the law was restarted after a gap longer than walls_timeout."""

    def update(self, walls: Walls, p: ControllerParams) -> tuple[DriveCommand, ControllerState]:
        """The command (source "autonomy") and state answering ``walls``."""
        if (p.controller, p.side) != self._law_key:
            self.law, self._law_key = make_controller(p.controller), (p.controller, p.side)
        elif self._last_stamp is not None and not 0.0 <= walls.stamp - self._last_stamp <= p.walls_timeout:
            self.law.reset()
            self.resets += 1
        dt = None if self._last_stamp is None else walls.stamp - self._last_stamp
        self._last_stamp = walls.stamp
        if walls.blind:
            self.law.reset()
            command = DriveCommand(stamp=walls.stamp, seq=walls.seq, source="autonomy", speed=0.0, steering_angle=0.0)
            state = ControllerState(stamp=walls.stamp, seq=walls.seq, controller=p.controller, mode="blind", side=p.side,
                                    desired_distance=p.desired_distance)
            self._last_steering = 0.0
            return command, state
        command, state = self.law.update(walls, p)
        if dt is not None and 0.0 < dt <= p.walls_timeout:
            step = car.MAX_STEERING_RATE_RADPS * dt
            limited = min(self._last_steering + step, max(self._last_steering - step, command.steering_angle))
            if limited != command.steering_angle:
                command = command.model_copy(update={"steering_angle": limited})
                state = state.model_copy(update={"steering_angle": limited})
        self._last_steering = command.steering_angle
        return command, state
