"""Vehicle model against the closed-form arc, the realism limits, collisions and obstacles."""

import math

import numpy as np
import pytest

from schemas import car
from schemas.messages import Pose
from schemas.scenario import Box, EndCondition, Goal, Moving, Post
from sim_bridge.lidar import PROFILES
from sim_bridge.occupancy_map import OccupancyMap, load_map
from sim_bridge.simulator import Simulator
from sim_bridge.vehicle import IDEAL, VehicleLimits, VehicleState, step


def open_room(size=20.0, res=0.05) -> OccupancyMap:
    n = int(size / res)
    blocked = np.zeros((n, n), dtype=bool)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    return OccupancyMap("room", res, (0.0, 0.0, 0.0), blocked)


@pytest.mark.parametrize("steer", [0.1, -0.25, 0.34])
def test_constant_steering_follows_the_closed_form_arc(steer):
    v, T, L = 1.5, 2.0, car.WHEELBASE_M
    s = VehicleState(0.0, 0.0, 0.0, speed=v, steering=steer)
    for _ in range(80):
        s = step(s, v, steer, T / 80, IDEAL)
    R = L / math.tan(steer)
    yaw = v * T / R
    assert s.x == pytest.approx(R * math.sin(yaw), abs=1e-9)
    assert s.y == pytest.approx(R * (1 - math.cos(yaw)), abs=1e-9)
    assert s.yaw == pytest.approx((yaw + math.pi) % (2 * math.pi) - math.pi, abs=1e-9)


def test_straight_line_and_limits_are_clipped():
    s = step(VehicleState(1.0, 2.0, math.pi / 2), 10.0, 1.0, 0.5, IDEAL)
    assert s.speed == car.MAX_SPEED_MPS and s.steering == car.MAX_STEERING_RAD


def test_acceleration_and_steering_rate_limits():
    lim = VehicleLimits(max_accel=3.5, max_steering_rate=3.2)
    s = VehicleState(0.0, 0.0, 0.0)
    for _ in range(10):
        s = step(s, 2.0, 0.34, 0.01, lim)
    assert s.speed == pytest.approx(0.35)
    assert s.steering == pytest.approx(0.32)
    for _ in range(100):
        s = step(s, 2.0, 0.34, 0.01, lim)
    assert s.speed == pytest.approx(2.0) and s.steering == pytest.approx(0.34)


def test_command_latency_delays_the_car():
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), limits=IDEAL, command_latency=0.1)
    sim.advance(1.0, 0.0, 0.05)
    assert sim.state.x == 5.0  # the command has not reached the wheels yet
    sim.advance(1.0, 0.0, 0.1)
    assert sim.state.x == pytest.approx(5.05)  # moved for the last 0.05 s only
    assert sim.travelled == pytest.approx(0.05)


def test_a_scan_that_reaches_the_stack_late_is_an_answer_that_acts_late():
    """Scan latency L and actuator latency A: the car moves exactly as with actuator latency L + A
    (the same states at every step, turning and braking included, to 0.1 mm), and not before L + A has passed;
    the scans keep the stamp of the time they were taken."""
    late = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), lidar_latency=0.05, command_latency=0.02)
    same = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), lidar_latency=0.0, command_latency=0.07)
    dt = 0.025
    for k in range(80):
        command = (2.0, 0.3) if k < 40 else (0.0, -0.2)
        scan = late.scan()
        assert scan.stamp == pytest.approx(k * dt)
        same.scan()
        late.advance(*command, dt)
        same.advance(*command, dt)
        if late.time < 0.07 - 1e-9:
            assert late.state.x == 5.0 and late.state.speed == 0.0
        # the same up to where floating point puts the sub-step boundaries (0.05 + 0.02 != 0.07)
        assert (late.state.x, late.state.y, late.state.yaw) == pytest.approx((same.state.x, same.state.y, same.state.yaw), abs=1e-4)
        assert late.state.speed == pytest.approx(same.state.speed, abs=1e-9)
    assert late.travelled > 1.0


def test_driving_into_a_wall_stops_the_car_at_the_footprint():
    grid = open_room()
    sim = Simulator(grid, Pose(x=18.0, y=10.0, yaw=0.0))
    for _ in range(200):
        sim.advance(1.0, 0.0, 0.025)
    assert sim.collided and sim.collision_with == "map" and sim.state.speed == 0.0
    front = sim.state.x + car.CAR_LENGTH_M - car.CAR_REAR_OVERHANG_M
    # the wall cell starts at x = 19.95; the nose stops within one sub-step (1 cm) of it
    assert 19.93 <= front < 19.95
    truth = sim.truth()
    assert truth.collision and truth.collision_with == "map"


def test_a_start_inside_a_wall_is_refused():
    with pytest.raises(ValueError, match="inside map"):
        Simulator(open_room(), Pose(x=0.1, y=10.0, yaw=0.0))


def test_thin_post_is_seen_by_the_lidar_and_collides():
    post = Post(name="chair leg", x=8.0, y=5.0, radius=0.01)
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), obstacles=[post])
    scan = sim.scan()
    ahead = scan.ranges[np.abs(scan.angles()) < 0.005]
    assert np.min(ahead) == pytest.approx(8.0 - 0.01 - 5.0 - car.LIDAR_X_OFFSET_M, abs=1e-5)
    for _ in range(200):
        sim.advance(2.0, 0.0, 0.025)
    assert sim.collision_with == "chair leg"
    nose = sim.state.x + car.CAR_LENGTH_M - car.CAR_REAR_OVERHANG_M
    assert 7.97 <= nose < 7.99


def test_box_blocks_beams_and_the_car():
    brick = Box(name="brick", x=8.0, y=5.0, length=0.2, width=0.1, yaw=math.pi / 2)
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), obstacles=[brick])
    r = sim.scan().ranges[540]  # straight ahead
    assert r == pytest.approx(8.0 - 0.05 - 5.0 - car.LIDAR_X_OFFSET_M, abs=1e-5)
    for _ in range(200):
        sim.advance(2.0, 0.0, 0.025)
    assert sim.collision_with == "brick"


def test_moving_foot_enters_the_path_at_a_distance():
    foot = Moving(name="foot", start=(9.0, 7.0), end=(9.0, 5.0), speed=1.0, at_distance=1.0, radius=0.06)
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), obstacles=[foot], limits=IDEAL, command_latency=0.0)
    ahead = lambda: float(sim.scan().ranges[540])
    assert ahead() > 10.0 or not np.isfinite(ahead())  # the path is clear: the foot waits off to the side
    sim.advance(1.0, 0.0, 0.9)
    assert sim.obstacles.circles[0, 1] == 7.0  # not yet triggered (0.9 m travelled)
    sim.advance(1.0, 0.0, 0.1)
    for _ in range(12):
        sim.advance(0.0, 0.0, 0.25)  # stand still while the foot walks in
    assert sim.obstacles.circles[0, 1] == pytest.approx(5.0)
    lx = sim.laser_position()[0]
    assert ahead() == pytest.approx(9.0 - 0.06 - lx, abs=1e-5)


def test_end_conditions():
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), end=EndCondition(distance=1.0))
    for _ in range(100):
        sim.advance(1.0, 0.0, 0.025)
    assert sim.finished and "travelled" in sim.end_reason and sim.state.speed == 0.0
    assert sim.travelled == pytest.approx(1.0, abs=0.03)
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), end=EndCondition(reach=Goal(x=7.0, y=5.0, radius=0.2)))
    for _ in range(100):
        sim.advance(1.0, 0.0, 0.025)
    assert sim.finished and "reached" in sim.end_reason
    assert 6.8 <= sim.state.x <= 6.85
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), end=EndCondition(time_limit=0.5))
    for _ in range(40):
        sim.advance(0.0, 0.0, 0.025)
    assert sim.finished and "time limit" in sim.end_reason


def test_ground_truth_wall_distance_is_perpendicular():
    g = load_map("generated/straight_corridor")  # walls at y = 1 and y = 3
    sim = Simulator(g, Pose(x=3.0, y=2.4, yaw=0.2), side="left")
    t = sim.truth()
    lx, ly = sim.laser_position()
    assert t.wall_distance == pytest.approx(3.0 - ly, abs=1e-4)
    assert t.wall_distance_right == pytest.approx(ly - 1.0, abs=1e-4)


def test_noise_and_dropouts_follow_the_seed():
    lidar = PROFILES["mit_sim"]
    a = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), lidar=lidar, seed=3).scan().ranges
    b = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), lidar=lidar, seed=3).scan().ranges
    c = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), lidar=lidar, seed=4).scan().ranges
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and a.size == 100
    from dataclasses import replace
    clean = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), lidar=replace(lidar, noise_std=0.0)).scan().ranges
    drop = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), lidar=replace(lidar, dropout=0.3, noise_std=0.0)).scan().ranges
    returns = np.isfinite(clean)
    lost = np.isinf(drop[returns]).mean()
    assert 0.1 < lost < 0.5  # about 30 % of the real returns vanish (REP 117: +inf)
    np.testing.assert_array_equal(drop[returns & np.isfinite(drop)], clean[returns & np.isfinite(drop)])


def test_a_foot_with_hold_steps_back_out():
    foot = Moving(name="foot", start=(9.0, 7.0), end=(9.0, 5.0), speed=1.0, at_time=0.0, hold=1.0)
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0), obstacles=[foot])
    ys = []
    for _ in range(20):
        sim.advance(0.0, 0.0, 0.25)
        ys.append(float(sim.obstacles.circles[0, 1]))
    assert ys[3] == pytest.approx(6.0)  # t = 1 s: half way in
    assert ys[7] == pytest.approx(5.0)  # t = 2 s: in the path
    assert ys[11] == pytest.approx(5.0)  # t = 3 s: end of the hold
    assert ys[15] == pytest.approx(6.0)  # t = 4 s: half way out
    assert ys[19] == pytest.approx(7.0)  # back where it started
    assert sim.truth().moving_obstacles == [(9.0, pytest.approx(7.0), 0.06)]


def test_the_default_car_is_the_car_of_schemas_car():
    lim = VehicleLimits()
    assert (lim.max_accel, lim.max_decel, lim.max_steering_rate) == (car.MAX_ACCEL_MPS2, car.MAX_DECEL_MPS2, car.MAX_STEERING_RATE_RADPS)
    sim = Simulator(open_room(), Pose(x=5.0, y=5.0, yaw=0.0))
    assert sim.limits == lim and sim.command_latency == car.COMMAND_LATENCY_S
    from schemas.params import SimParams
    from sim_bridge.simulator import make_simulator
    live = make_simulator(SimParams())
    assert live.limits == lim and live.command_latency == car.COMMAND_LATENCY_S


@pytest.mark.parametrize("accel, decel", [(3.5, 3.5), (2.0, 5.0), (6.0, 1.5)])
@pytest.mark.parametrize("v0", [0.5, 1.0, 2.0, 4.0])
def test_braking_takes_v_over_decel_and_v_squared_over_2_decel(accel, decel, v0):
    lim = VehicleLimits(max_accel=accel, max_decel=decel)
    s, t, h = VehicleState(0.0, 0.0, 0.0, speed=v0), 0.0, 0.001
    while s.speed > 0.0:
        s = step(s, 0.0, 0.0, h, lim)
        t += h
    assert s.speed == 0.0
    assert t == pytest.approx(v0 / decel, abs=1.5 * h)  # to the sub-step, float sums aside
    assert s.x == pytest.approx(v0 * v0 / (2 * decel), abs=v0 * h)
    # and speeding up back to v0 takes v0 / accel
    t = 0.0
    while s.speed < v0:
        s = step(s, v0, 0.0, h, lim)
        t += h
    assert t == pytest.approx(v0 / accel, abs=1.5 * h)


def test_a_reversal_brakes_to_zero_then_accelerates():
    lim = VehicleLimits(max_accel=1.0, max_decel=4.0)
    s = step(VehicleState(0.0, 0.0, 0.0, speed=1.0), -4.0, 0.0, 0.5, lim)
    # 0.25 s braking 1 -> 0 at 4 m/s^2, then 0.25 s at 1 m/s^2 backwards
    assert s.speed == pytest.approx(-0.25)


def test_simulator_stops_after_latency_plus_braking():
    v0 = 2.0
    sim = Simulator(open_room(), Pose(x=3.0, y=5.0, yaw=0.0), limits=VehicleLimits(max_decel=5.0), command_latency=0.02)
    while sim.state.speed < v0:
        sim.advance(v0, 0.0, 0.025)
    x0, t0 = sim.state.x, sim.time
    while sim.state.speed > 0.0:
        sim.advance(0.0, 0.0, 0.001)
    assert sim.time - t0 == pytest.approx(0.02 + v0 / 5.0, abs=0.0015)
    assert sim.state.x - x0 == pytest.approx(v0 * 0.02 + v0 * v0 / (2 * 5.0), abs=0.005)


class CountingSimulator(Simulator):
    """The real simulator, counting its collision checks (one per sub-step)."""

    checks = 0

    def footprint_hit(self, s):
        self.checks += 1
        return super().footprint_hit(s)


@pytest.mark.parametrize("speed, steering", [(1e308, 0.0), (-1e308, 1e308), (1e5, -1e5), (float("nan"), float("inf"))])
def test_an_absurd_command_costs_what_the_top_speed_costs(speed, steering):
    """Sub-steps follow the clipped speed: a command of 1e308 m/s costs the same as 4 m/s."""
    def checks(v, s):
        sim = CountingSimulator(open_room(), Pose(x=5.0, y=10.0, yaw=0.0), limits=IDEAL)
        sim.advance(v, s, 0.025)
        sim.advance(v, s, 0.025)
        return sim.checks, sim
    top, _ = checks(math.copysign(car.MAX_SPEED_MPS, speed) if speed == speed else 0.0, 0.0)
    absurd, sim = checks(speed, steering)
    assert absurd <= top
    assert abs(sim.state.speed) <= car.MAX_SPEED_MPS and abs(sim.state.steering) <= car.MAX_STEERING_RAD
    assert math.isfinite(sim.state.x) and math.isfinite(sim.state.y)
