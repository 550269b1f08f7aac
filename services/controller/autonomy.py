"""The controller's core as every runner uses it (the service, the in-process run, the tests):
the selected law, behind two rules no law may skip.

- A **blind** scan (``Walls.blind``: too few beams ahead carry a measurement) gets zero speed and
  straight wheels, not the law's "open space" answer: without a measurement the car cannot tell
  open space from a wall it cannot see.
- **steering rate**: the command's steering moves at most ``MAX_STEERING_RATE_RADPS`` (the car's
  servo) times the time since the last command (scan stamps), so no law asks the wheels for a jump
  they cannot make, and a one-scan glitch in the walls moves the wheels by at most that much.
- **recovery's choice** (``RecoveryState.choice``): after a hold that a plain retry did not clear,
  recovery asks for a different choice past the place (services/recovery/core.py decides which,
  when and for how long). ``pass_corner`` / ``pass_end``: the law sees the followed side's wall
  scene without its corner / its wall end (``without``), so a law that plans on the scene
  (pursuit; corner_cut for corners) follows the followed wall's line past the corner it turned at,
  or past the opening it turned into. Laws that do not read the scene are not affected by these.
  ``other_side``: the law follows the other wall (``ControllerParams.side`` flipped; the law
  starts afresh on the switch and on the switch back). The laws themselves know nothing of it.
  Safety still judges every command, so a choice that leads at a wall ends in a stop.
- **walls_timeout**: when the walls' stamps jump by more than ``walls_timeout`` (perception
  stalled or scans were lost), the law's memory (derivative, integral, held corners) describes a
  world that is gone, so the law starts afresh instead of differentiating across the gap.
"""

from __future__ import annotations

from schemas import car
from schemas.messages import ControllerState, DriveCommand, RecoveryState, Walls
from schemas.params import ControllerParams
from services.controller.laws import ControlLaw, make_controller
from services.perception.scene import scene_of


def without(walls: Walls, side: str, event: str) -> Walls:
    """``walls`` with the scene on ``side`` stripped of its ``event`` ("corner" or "end"; the
    followed wall stays): what the law sees while recovery asks it to pass that event."""
    scene = scene_of(walls, side)
    if scene is None or getattr(scene, event) is None:
        return walls
    return walls.model_copy(update={f"scene_{side}": scene.model_copy(update={event: None})})


class Autonomy:
    def __init__(self, p: ControllerParams) -> None:
        self.law: ControlLaw = make_controller(p.controller)
        self._law_key = (p.controller, p.side)
        self._last_stamp: float | None = None
        self._last_steering = 0.0
        self.resets = 0
        """Times the law was restarted after a gap longer than walls_timeout."""

    def update(self, walls: Walls, p: ControllerParams, recovery: RecoveryState | None = None) -> tuple[DriveCommand, ControllerState]:
        """The command (source "autonomy") and state answering ``walls``; ``recovery``: the
        recovery's latest state before these walls (its ``choice``), None without one."""
        choice = recovery.choice if recovery is not None else ""
        if choice == "other_side":
            p = p.model_copy(update={"side": "right" if p.side == "left" else "left"})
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
        seen = without(walls, p.side, choice[len("pass_"):]) if choice.startswith("pass_") else walls
        command, state = self.law.update(seen, p)
        if choice:
            state = state.model_copy(update={"choice": choice})
        if dt is not None and 0.0 < dt <= p.walls_timeout:
            step = car.MAX_STEERING_RATE_RADPS * dt
            limited = min(self._last_steering + step, max(self._last_steering - step, command.steering_angle))
            if limited != command.steering_angle:
                command = command.model_copy(update={"steering_angle": limited})
                state = state.model_copy(update={"steering_angle": limited})
        self._last_steering = command.steering_angle
        return command, state
