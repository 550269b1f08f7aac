"""Control laws on synthetic walls: signs, modes, corners of every angle, stamp-based time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas import car
from schemas.messages import FollowedWall, Walls, WallSegment
from schemas.params import ControllerParams, ParamError
from services.perception import scene as wg
from services.perception.scene import scene_of
from schemas.params import PerceptionParams
from services.controller.common import PID
from services.controller.corner_cut import arc_phase
from services.controller.laws import CONTROLLERS, make_controller
from services.controller.pursuit import build_path

R_TURN = car.turning_radius()


def seg(x0: float, y0: float, x1: float, y1: float) -> WallSegment:
    dx, dy = x1 - x0, y1 - y0
    length = math.hypot(dx, dy)
    nx, ny = -dy / length, dx / length
    r = nx * x0 + ny * y0
    if r < 0:
        nx, ny, r = -nx, -ny, -r
    return WallSegment(x0=x0, y0=y0, x1=x1, y1=y1, r=r, theta=math.atan2(ny, nx), n_points=int(length / 0.01))


def walls(segments: list[WallSegment], left: int | None = None, right: int | None = None, front: float = math.inf, stamp: float = 1.0) -> Walls:
    def followed(i: int | None, side: str) -> FollowedWall | None:
        if i is None:
            return None
        s = segments[i]
        angle = math.atan2(s.y1 - s.y0, s.x1 - s.x0)
        angle = (angle + math.pi / 2) % math.pi - math.pi / 2
        return FollowedWall(side=side, distance=s.r, angle=angle, segment=i)

    return Walls(stamp=stamp, seq=int(stamp * 40), segments=segments, left=followed(left, "left"), right=followed(right, "right"), front_distance=front)


def mirror(w: Walls) -> Walls:
    """The same scene reflected across the car's x axis (left <-> right)."""
    segs = [seg(s.x0, -s.y0, s.x1, -s.y1) for s in w.segments]
    out = walls(segs, front=w.front_distance, stamp=w.stamp)
    return out.model_copy(update={
        "left": None if w.right is None else w.right.model_copy(update={"side": "left", "angle": -w.right.angle}),
        "right": None if w.left is None else w.left.model_copy(update={"side": "right", "angle": -w.left.angle}),
    })


def steer(name: str, w: Walls, **params) -> tuple[float, str]:
    command, state = make_controller(name).update(w, ControllerParams(controller=name, **params))
    assert command.stamp == w.stamp and command.seq == w.seq and command.source == "autonomy"
    assert state.controller == name and state.steering_angle == command.steering_angle
    assert abs(command.steering_angle) <= car.MAX_STEERING_RAD + 1e-12
    return command.steering_angle, state.mode


LAWS = sorted(CONTROLLERS)


# --- common pieces -----------------------------------------------------------------------------

def test_pid_uses_stamps_and_skips_duplicates() -> None:
    pid = PID()
    assert pid.step(0.1, 0.0, 1.0, 0.0, 1.0, 0.2) == pytest.approx(0.1)  # no derivative yet
    assert pid.step(0.2, 0.1, 1.0, 0.0, 1.0, 0.2) == pytest.approx(0.2 + 1.0)  # (0.2 - 0.1) / 0.1
    assert pid.step(0.3, 0.1, 1.0, 0.0, 1.0, 0.2) == pytest.approx(0.3)  # same stamp: no derivative
    assert pid.step(0.3, 0.05, 1.0, 0.0, 1.0, 0.2) == pytest.approx(0.3)  # out of order


def test_pid_integral_is_clamped() -> None:
    pid = PID()
    for k in range(200):
        out = pid.step(1.0, k * 0.025, 0.0, 2.0, 0.0, 0.2)
    assert out == pytest.approx(0.2)


def test_every_law_is_selectable_and_unknown_names_are_refused() -> None:
    assert set(LAWS) == {"lookahead_pid", "dual_mode", "corner_cut", "pursuit"}
    with pytest.raises(ParamError, match="controller"):
        ControllerParams().merged({"controller": "magic"})
    with pytest.raises(ParamError, match="speed"):
        ControllerParams().merged({"speed": 9.0})
    with pytest.raises(ParamError, match="desired_distance"):
        ControllerParams().merged({"desired_distance": 0.0})
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("magic")


# --- every law: the basic signs ---------------------------------------------------------------

@pytest.mark.parametrize("name", LAWS)
def test_too_close_to_the_left_wall_steers_right(name: str) -> None:
    w = walls([seg(-1.0, 0.35, 6.0, 0.35)], left=0)
    assert steer(name, w, side="left")[0] < 0


@pytest.mark.parametrize("name", LAWS)
def test_too_far_from_the_right_wall_steers_right(name: str) -> None:
    w = walls([seg(-1.0, -1.0, 6.0, -1.0)], right=0)
    assert steer(name, w, side="right")[0] < 0


@pytest.mark.parametrize("name", LAWS)
def test_on_the_line_and_parallel_goes_straight(name: str) -> None:
    w = walls([seg(-1.0, 0.6, 6.0, 0.6)], left=0)
    assert steer(name, w, side="left")[0] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("name", LAWS)
@settings(max_examples=40, deadline=None)
@given(d=st.floats(0.3, 1.5), yaw=st.floats(-0.5, 0.5), front=st.floats(1.0, 6.0))
def test_mirrored_scene_mirrors_the_steering(name: str, d: float, yaw: float, front: float) -> None:
    """Following the right wall of the mirrored scene is the same law with the opposite sign."""
    c, s = math.cos(yaw), math.sin(yaw)
    pts = [(-1.0, d), (front, d), (front, -3.0)]
    rot = [(c * x - s * y, s * x + c * y) for x, y in pts]
    w = walls([seg(*rot[0], *rot[1]), seg(*rot[1], *rot[2])], left=0, front=front)
    left, mode_l = steer(name, w, side="left")
    right, mode_r = steer(name, mirror(w), side="right")
    assert right == pytest.approx(-left, abs=1e-9) and mode_l == mode_r


# --- the report's laws -------------------------------------------------------------------------

def test_lookahead_pid_turns_hard_when_the_front_is_nearer_than_1_5_sqrt_v() -> None:
    w_far = walls([seg(-1.0, 0.6, 6.0, 0.6)], left=0, front=1.6)
    w_near = w_far.model_copy(update={"front_distance": 1.4})
    assert steer("lookahead_pid", w_far, speed=1.0)[1] == "pid"
    assert steer("lookahead_pid", w_near, speed=1.0) == (-car.MAX_STEERING_RAD, "corner")
    assert steer("lookahead_pid", w_near, speed=1.0, side="right")[0] == car.MAX_STEERING_RAD
    assert steer("lookahead_pid", w_near, speed=0.8)[1] == "pid"  # 1.5 * sqrt(0.8) = 1.34 < 1.4


def test_dual_mode_switches_at_0_1_m_and_has_gains_per_mode() -> None:
    near = walls([seg(-1.0, 0.65, 6.0, 0.75)], left=0)  # ~0.08 m too far and angled
    far = walls([seg(-1.0, 0.8, 6.0, 0.8)], left=0)
    assert steer("dual_mode", near)[1] == "angle"
    assert steer("dual_mode", far)[1] == "distance"
    a1, _ = steer("dual_mode", near, angle_kp=1.0, angle_kd=0.0)
    a2, _ = steer("dual_mode", near, angle_kp=2.0, angle_kd=0.0, distance_kp=9.0)
    assert a2 == pytest.approx(2 * a1) and a1 > 0  # the wall turns left ahead: follow it left
    d1, _ = steer("dual_mode", far, distance_kp=1.0, distance_kd=0.0, angle_kp=9.0)
    assert d1 == pytest.approx(0.2)  # error -0.2 m, away sign -1 for the left wall


def test_dual_mode_integral_removes_a_steady_offset() -> None:
    law = make_controller("dual_mode")
    p = ControllerParams(distance_kp=0.0, distance_kd=0.0, distance_ki=1.0)
    w = walls([seg(-1.0, 0.8, 6.0, 0.8)], left=0)
    outs = [law.update(w.model_copy(update={"stamp": 1.0 + k * 0.025}), p)[0].steering_angle for k in range(5)]
    assert outs[0] == 0.0 and outs[-1] == pytest.approx(4 * 0.025 * 0.2)


def test_dual_mode_hard_turn_starts_at_r_turn_plus_d_and_ends_with_hysteresis() -> None:
    law = make_controller("dual_mode")
    p = ControllerParams()
    side = [seg(-1.0, 0.6, 6.0, 0.6)]
    start = R_TURN + p.desired_distance
    modes = []
    for k, front in enumerate([start + 0.05, start - 0.05, start + 0.2, start + 0.35]):
        command, state = law.update(walls(side, left=0, front=front, stamp=1.0 + k * 0.025), p)
        modes.append(state.mode)
    assert modes == ["angle", "corner", "corner", "angle"]


def test_corner_cut_centre_is_rho_plus_d_from_both_walls_for_every_corner_angle() -> None:
    d, rho = 0.6, 0.6
    for interior in (45.0, 60.0, 90.0, 120.0, 150.0):
        a = math.radians(180.0 - interior)  # the front wall turns right by this much
        corner = np.array([3.0, 0.6])
        far = corner + 4.0 * np.array([math.cos(-a), math.sin(-a)])
        w = walls([seg(-1.0, 0.6, *corner), seg(*corner, *far)], left=0)
        found = wg.concave_corner(w, 0, "left")
        assert found is not None and found.front == 1 and found.corner == pytest.approx(corner)
        phase, error, centre = arc_phase(w, 0, 1, "left", d, rho)
        assert phase == "before" and error == pytest.approx(0.0)
        for s in w.segments:
            assert s.r - wg.dot(wg.normal(s), centre) == pytest.approx(rho + d)


def test_corner_cut_arc_error_is_distance_to_centre_minus_radius() -> None:
    # Left wall y = 0.6, front wall x = 1.0: centre (1.0 - 1.2, 0.6 - 1.2) = (-0.2, -0.6).
    w = walls([seg(-1.0, 0.6, 1.0, 0.6), seg(1.0, 0.6, 1.0, -4.0)], left=0, front=1.0)
    phase, error, centre = arc_phase(w, 0, 1, "left", 0.6, 0.6)
    assert phase == "arc" and centre == pytest.approx([-0.2, -0.6])
    assert error == pytest.approx(math.hypot(0.2, 0.6) - 0.6)
    command, state = make_controller("corner_cut").update(w, ControllerParams(controller="corner_cut"))
    assert state.mode == "corner_arc" and command.steering_angle < -0.3  # turning right, near full lock
    assert (state.target_x, state.target_y) == pytest.approx((-0.2, -0.6))


def test_corner_cut_after_the_arc_follows_the_front_wall() -> None:
    # Past the second tangent point: centre (0.5 - 1.2, 1.5 - 1.2) = (-0.7, 0.3), the car beside
    # the front wall's part of the path, 0.5 m from that wall.
    w = walls([seg(-3.0, 1.5, 0.5, 1.5), seg(0.5, 1.5, 0.5, -4.0)], left=0)
    phase, error, centre = arc_phase(w, 0, 1, "left", 0.6, 0.6)
    assert centre == pytest.approx([-0.7, 0.3])
    assert phase == "after" and error == pytest.approx(0.1)


# --- our pursuit -------------------------------------------------------------------------------

def test_pursuit_plans_an_arc_at_a_concave_corner() -> None:
    w = walls([seg(-1.0, 0.6, 2.0, 0.6), seg(2.0, 0.6, 2.0, -4.0)], left=0, front=2.0)
    path, mode, (a0, a1) = build_path(w, scene_of(w, "left"), ControllerParams())
    poly = np.array(path)
    assert mode == "concave" and a0 < a1 < math.inf
    # The path ends on the front wall's offset line x = 1.4, heading -y (a right turn).
    assert poly[-1][0] == pytest.approx(1.4) and poly[-1][1] < -4.0
    # Every path point stays at least d from both walls.
    assert (poly[:, 0] <= 1.4 + 1e-9).all() and (poly[:, 1] <= 1e-9).all()
    s, mode = steer("pursuit", w)
    assert mode == "concave" and s < 0


def test_pursuit_turns_toward_the_wall_at_a_convex_corner() -> None:
    w = walls([seg(-1.0, 0.6, 0.3, 0.6)], left=0)  # the left wall ends just ahead: a left turn
    s, mode = steer("pursuit", w)
    assert mode == "convex" and s > 0.1
    poly, _, _ = build_path(w, scene_of(w, "left"), ControllerParams())
    assert poly[-1][1] > 2.0  # heading +y after the turn


def test_pursuit_drives_straight_past_a_doorway() -> None:
    w = walls([seg(-1.0, 0.6, 0.8, 0.6), seg(1.7, 0.6, 6.0, 0.6)], left=0)  # 0.9 m door
    s, mode = steer("pursuit", w)
    assert mode == "doorway" and s == pytest.approx(0.0, abs=1e-6)
    # a wider gap is a corner: perception's scene decides, pursuit turns round it
    assert scene_of(w, "left", PerceptionParams(door_gap=0.5)).end.kind == "convex"


def test_pursuit_seeks_a_wall_and_goes_straight_in_open_space() -> None:
    ahead = walls([seg(3.0, 2.0, 3.0, -2.0)])  # nothing to the left; a wall ahead
    s, mode = steer("pursuit", ahead)
    assert mode == "seek" and s < 0  # follow it with the wall on the left: turn right
    assert steer("pursuit", walls([])) == (0.0, "open")


def test_pursuit_lookahead_grows_with_speed() -> None:
    w = walls([seg(-1.0, 0.9, 8.0, 0.9)], left=0)  # 0.3 m too far
    slow, _ = steer("pursuit", w, speed=0.5)
    fast, _ = steer("pursuit", w, speed=3.0)
    assert slow > fast > 0  # both steer left, the faster one more gently
    _, state = make_controller("pursuit").update(w, ControllerParams(speed=3.0))
    assert state.distance_error == pytest.approx(-0.3) and math.hypot(state.target_x, state.target_y) > 1.5


def test_pursuit_corner_speed_limits_the_command_only_in_turns() -> None:
    corner = walls([seg(-1.0, 0.6, 2.0, 0.6), seg(2.0, 0.6, 2.0, -4.0)], left=0, front=2.0)
    straight = walls([seg(-1.0, 0.6, 8.0, 0.6)], left=0)
    law = make_controller("pursuit")
    p = ControllerParams(controller="pursuit", speed=3.0, corner_speed=1.5)
    assert law.update(corner, p)[0].speed == 1.5
    assert law.update(straight, p)[0].speed == 3.0


def test_pursuit_holds_its_steering_through_a_brief_wall_dropout() -> None:
    law = make_controller("pursuit")
    p = ControllerParams()
    seen = walls([seg(-1.0, 0.9, 8.0, 0.9)], left=0, stamp=1.0)
    first = law.update(seen, p)[0].steering_angle
    assert first > 0
    held, state = law.update(walls([], stamp=1.1), p)
    assert state.mode == "hold" and held.steering_angle == first
    later, state = law.update(walls([], stamp=1.5), p)  # gone for longer than HOLD_S
    assert state.mode == "open" and later.steering_angle == 0.0


def test_pursuit_turns_hard_when_blind_with_a_wall_close_ahead() -> None:
    blind = walls([], front=1.0)
    assert steer("pursuit", blind) == (-car.MAX_STEERING_RAD, "corner")
    assert steer("pursuit", blind, side="right") == (car.MAX_STEERING_RAD, "corner")
    assert steer("pursuit", walls([], front=R_TURN + 0.7))[1] == "open"


def test_a_door_jamb_is_no_corner_and_the_door_is_passed() -> None:
    # Left wall, a 0.9 m door with its far jamb running away from the car into the room beyond.
    w = walls([seg(-1.0, 0.6, 0.8, 0.6), seg(1.7, 2.0, 1.7, 0.6), seg(1.7, 0.6, 6.0, 0.6)], left=0)
    assert wg.concave_corner(w, 0, "left") is None
    assert steer("pursuit", w)[1] == "doorway"


def test_an_acute_corner_is_found_beyond_a_wall_cut_short() -> None:
    # Perception stopped the left wall 0.8 m before the corner of a 45-degree (interior) turn.
    corner = (3.2, 0.6)
    w = walls([seg(-1.0, 0.6, 2.4, 0.6), seg(*corner, corner[0] - 5.0, corner[1] - 5.0)], left=0)
    found = wg.concave_corner(w, 0, "left")
    assert found is not None and found.corner == pytest.approx(corner)
    assert math.degrees(found.turn) == pytest.approx(-135.0)
    assert steer("pursuit", w)[1] == "concave"


# --- recovery's choice ----------------------------------------------------------------------------

def test_recovery_choices_change_what_the_law_sees_and_nothing_else() -> None:
    """RecoveryState.choice (services/controller/autonomy.py): pass_corner / pass_end show the law
    the followed wall without its corner / its end, so it follows the wall's line past it;
    other_side follows the other wall; without a choice the same walls turn as always."""
    from schemas.messages import RecoveryState
    from services.controller.autonomy import Autonomy, without

    p = ControllerParams()
    for w, turn, event in ((walls([seg(-1.0, 0.6, 2.0, 0.6), seg(2.0, 0.6, 2.0, -4.0)], left=0, front=2.0), "concave", "corner"),
                           (walls([seg(-1.0, 0.6, 0.3, 0.6)], left=0), "convex", "end")):
        alone = Autonomy(p).update(w, p)
        assert alone[1].mode == turn and alone[1].choice == ""
        for recovery in (None, RecoveryState(stamp=0.9)):
            assert Autonomy(p).update(w, p, recovery) == alone
        choice = f"pass_{event}"
        command, state = Autonomy(p).update(w, p, RecoveryState(stamp=0.9, choice=choice))
        assert state.mode != turn and state.choice == choice and state.side == "left"
        stripped, scene = without(w, "left", event).scene("left"), scene_of(w, "left")
        assert getattr(stripped, event) is None and stripped.segment == scene.segment
        other = "end" if event == "corner" else "corner"
        assert getattr(stripped, other) == getattr(scene, other)  # only the one event is passed

    # other_side: a wall on each side, 0.6 m left and 1.0 m right; following the right one at 0.6
    # m steers right, toward it
    w = walls([seg(-1.0, 0.6, 6.0, 0.6), seg(-1.0, -1.0, 6.0, -1.0)], left=0, right=1)
    assert abs(Autonomy(p).update(w, p)[0].steering_angle) < 1e-6
    command, state = Autonomy(p).update(w, p, RecoveryState(stamp=0.9, choice="other_side"))
    assert state.side == "right" and state.choice == "other_side" and command.steering_angle < -0.01
