"""The report's corner-cut algorithm (section 2.6), which it described but never got robust.

At a concave corner (the followed wall meets a wall ahead) both wall lines are offset toward the
car by rho + d_t; their intersection is the centre of an arc of radius rho that runs at d_t from
both walls (the report: rho = d_t, so the offset is 2 d_t; ``arc_radius`` chooses another). The
turn has three phases, told apart by the car's angular position about the centre:
  before the arc: error d_t - distance to the followed wall;
  on the arc:     error d_t - ((rho + d_t) - distance to the centre) = |centre| - rho;
  after the arc:  error d_t - distance to the front wall (it becomes the followed wall).
Before the arc (and away from corners) it is the dual-mode controller without the hard turn; on
and after the arc the error goes to a distance PD (its own gains, arc_kp/arc_kd), on the arc plus
the arc's curvature as a feed-forward. Works for right, acute and obtuse
corners alike: nothing here assumes the angle between the walls.
"""

from __future__ import annotations

import math


from schemas.messages import ControllerState, DriveCommand, Walls
from schemas.params import ControllerParams
from services import wall_geometry as wg
from services.perception.scene import scene_of
from services.controller.common import PID, away_sign, outputs
from services.controller.dual_mode import DualModeController


def _sign(x: float) -> float:
    return (x > 0.0) - (x < 0.0)


def arc_phase(walls: Walls, followed: int, front: int, side: str, d: float, rho: float):
    """(phase, error, centre) for the corner between walls ``followed`` and ``front``."""
    s, t = walls.segments[followed], walls.segments[front]
    n_s, n_t = wg.normal(s), wg.normal(t)
    centre = wg.intersect(n_s, s.r - (rho + d), n_t, t.r - (rho + d))
    if centre is None:
        return None
    v = wg.scale(-1.0, centre)  # car (laser origin) relative to the centre
    total = _sign(wg.cross(n_s, n_t))
    inside = _sign(wg.cross(n_s, v)) == total and _sign(wg.cross(v, n_t)) == total
    if inside:
        return "arc", wg.norm(v) - rho, centre
    # Outside: before the arc if the car has not yet passed the tangent point on the followed wall.
    t1 = wg.along(centre, rho, n_s)
    if -wg.dot(t1, wg.travel(s, side)) < 0.0:
        return "before", d - s.r, centre
    return "after", d - t.r, centre


class CornerCutController:
    name = "corner_cut"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.straight = DualModeController()
        self.arc_pid = PID()

    def update(self, walls: Walls, p: ControllerParams) -> tuple[DriveCommand, ControllerState]:
        scene = scene_of(walls, p.side)  # perception's corner, acted on once confirmed
        corner = None if scene is None or scene.corner is None or not scene.corner.confirmed else scene.corner
        rho = p.arc_radius if p.arc_radius > 0 else p.desired_distance
        phase = None
        if corner is not None and 0 <= corner.other < len(walls.segments):
            phase = arc_phase(walls, scene.segment, corner.other, p.side, p.desired_distance, rho)
        if phase is None or phase[0] == "before":
            self.arc_pid.reset()
            no_turn = p.model_copy(update={"corner_turn": False})
            command, state = self.straight.update(walls, no_turn)
            return command, state.model_copy(update={"controller": self.name})
        name, error, centre = phase
        away = away_sign(p.side)
        steering = away * self.arc_pid.step(error, walls.stamp, p.arc_kp, 0.0, p.arc_kd, p.integral_limit)
        if name == "arc":
            steering += away * math.atan(p.wheelbase / rho)
        return outputs(self.name, walls, p, f"corner_{name}", steering, distance_error=error, target=(float(centre[0]), float(centre[1])))

