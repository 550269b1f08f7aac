"""The simulator's fast paths give exactly what the plain ones give: the compiled sub-step loop
(worlds without obstacles) the Python loop's states, a later scan (a copy of the run's first) the
validating constructor's message, and side_distances' bounded first cast the 20 m cast's minima.
The golden runs drive the kinematic car only; these cover the single-track model too."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.messages import LaserScan, MAX_STAMP_S, Pose
from schemas.params import SimParams
from sim_bridge.lidar import cast_beams
from sim_bridge.occupancy_map import load_map
from sim_bridge.simulator import SIDE_RANGE_M, Simulator, _SIDE_COS, _SIDES_COS, _SIDES_SIN, make_simulator
from sim_bridge.vehicle import VehicleState


class PythonLoop(Simulator):
    """Overrides footprint_hit (with the same check), which keeps _move on its Python loop."""

    def footprint_hit(self, s):
        return super().footprint_hit(s)


def _commands(n: int):
    for i in range(n):
        if i % 97 == 13:
            yield float("nan"), 0.1
        elif i % 89 == 7:
            yield 9.0, -2.0  # beyond the limits
        elif 200 <= i < 240:
            yield -1.0, 0.3  # reversing
        elif i % 150 < 75:
            yield 4.0, 0.3 * math.sin(i / 9.0)
        else:
            yield 1.0 + 0.5 * math.sin(i / 30.0), 0.05 * math.sin(i / 20.0)


@pytest.mark.parametrize("world", [
    dict(vehicle_model="single_track", vehicle_profile="f1tenth"),
    dict(),
    dict(realism=False),
    dict(vehicle_model="single_track", vehicle_profile="f1tenth", lidar_latency=0.03, end={"distance": 12.0, "time_limit": 60.0}),
])
def test_the_compiled_sub_step_loop_moves_the_car_exactly_as_the_python_loop(world):
    p = SimParams(seed=3, **world)
    fast = make_simulator(p)
    slow = make_simulator(p)
    slow.__class__ = PythonLoop
    collisions = 0
    for k, (v, s) in enumerate(_commands(400)):
        dt = 0.025 if k % 50 != 17 else 0.013
        fast.advance(v, s, dt)
        slow.advance(v, s, dt)
        assert fast.state == slow.state, k  # dataclass equality: every field, exactly
        assert (fast.time, fast.travelled, fast.collided, fast.collision_with, fast.finished, fast.odom_pose) == \
               (slow.time, slow.travelled, slow.collided, slow.collision_with, slow.finished, slow.odom_pose), k
        if fast.collided:
            collisions += 1
            fast.reset(fast.start)
            slow.reset(slow.start)
    assert collisions >= 2 or fast.finished  # the walls stopped the car: the hit branch ran too


def test_many_commands_taking_effect_within_one_step_move_the_car_as_the_python_loop():
    """Ten commands queued by short steps all take effect in the next long one: eleven stretches,
    more than the compiled path's first buffer holds."""
    p = SimParams(vehicle_model="single_track", vehicle_profile="f1tenth", lidar_latency=0.05)
    fast, slow = make_simulator(p), make_simulator(p)
    slow.__class__ = PythonLoop
    for k in range(30):
        for sim in (fast, slow):
            for i in range(10):
                sim.advance(1.0 + 0.2 * i, 0.03 * (i - 5), 0.001)
            sim.advance(2.0, -0.1, 0.2 if k % 2 else 0.05)
        assert fast.state == slow.state and fast.time == slow.time and fast.travelled == slow.travelled, k
    assert len(fast._segments) > 8 and fast.travelled > 1.0


def test_a_later_scan_is_the_message_the_validating_constructor_builds():
    sim = make_simulator(SimParams(vehicle_model="single_track", vehicle_profile="f1tenth", datasheet_noise=True))
    sim.scan()
    for _ in range(3):
        sim.advance(2.0, 0.1, 0.025)
        scan = sim.scan()
        built = LaserScan(**{k: getattr(scan, k) for k in scan.model_fields_set})
        assert scan.model_fields_set == built.model_fields_set
        for name in LaserScan.model_fields:
            a, b = getattr(scan, name), getattr(built, name)
            if isinstance(a, np.ndarray):
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
            else:
                assert type(a) is type(b) and a == b, name
    sim.time = MAX_STAMP_S  # a stamp the constructor refuses is still refused
    with pytest.raises(ValueError):
        sim.scan()


@pytest.mark.parametrize("name", ["building_31", "generated/l_corner_right"])
def test_side_distances_first_cast_to_any_bound_gives_the_20_m_minima(name):
    grid = load_map(name)
    rng = np.random.default_rng(5)
    r, c = np.argwhere(grid.distance > 12)[0]
    x, y = grid.grid_to_world(c + 0.5, r + 0.5)
    sim = Simulator(grid, Pose(x=float(x), y=float(y), yaw=0.0))
    cells = np.argwhere(~grid.blocked)[rng.integers(int((~grid.blocked).sum()), size=1500)]
    xs, ys = grid.grid_to_world(cells[:, 1] + rng.random(len(cells)), cells[:, 0] + rng.random(len(cells)))
    n = _SIDE_COS.size
    for k, (x, y) in enumerate(zip(xs, ys)):
        sim.state = VehicleState(x=float(x), y=float(y), yaw=float(rng.uniform(-math.pi, math.pi)))
        lx, ly = sim.laser_position()
        full = cast_beams(grid, lx, ly, sim.state.yaw, _SIDES_COS, _SIDES_SIN, SIDE_RANGE_M)
        want = (float(np.min(full[:n])), float(np.min(full[n:])))
        if k % 2:  # a bound at, just above or just below the farther minimum (where rounding could bite)
            m = max(v for v in want if math.isfinite(v)) if any(map(math.isfinite, want)) else 1.0
            sim._side_bound = float(m * rng.choice([1.0, 1 + 1e-15, 1 - 1e-15, 1 / 0.99, 1 / 0.99 + 1e-15, 1 / 0.99 - 1e-15]))
        else:  # whatever the last pose left, or any bound
            sim._side_bound = float(rng.choice([sim._side_bound, 0.05, 0.5, rng.uniform(0.0, SIDE_RANGE_M)]))
        assert sim.side_distances() == want, (x, y)
