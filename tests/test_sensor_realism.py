"""Sensor realism options of the simulated LiDAR (all off by default): per-beam motion
distortion against an analytic case, dropout bursts, frozen and blind faults, too-close returns,
datasheet noise; and the defaults leave the scan as it was."""

import math
from dataclasses import replace

import numpy as np
import pytest

from schemas.messages import Pose
from schemas.params import SimParams
from schemas.scenario import parse_scenario
from sim_bridge.simulator import make_simulator
from sim_bridge.lidar import PROFILES
from sim_bridge.occupancy_map import load_map
from sim_bridge.simulator import Simulator
from sim_bridge.vehicle import VehicleState, limits_for

GRID = load_map("generated/straight_corridor")  # free x 0.5..16.5, y 1..3: the end wall at x = 16.5
UST = PROFILES["ust10lx"]


def sim_at(x, speed, lidar=UST, limits=None, **kw):
    sim = Simulator(GRID, Pose(x=x, y=2.0, yaw=0.0), lidar, **({"limits": limits} if limits else {}), **kw)
    sim.state = VehicleState(x=x, y=2.0, yaw=0.0, speed=speed)
    return sim


def ahead(scan):
    """Beams within 20 deg of straight ahead: they hit the end wall (the side walls are 1 m off)."""
    a = scan.angles()
    return np.nonzero(np.abs(a) < math.radians(20.0))[0], a


@pytest.mark.parametrize("limits", [None, limits_for("f1tenth", "single_track")])
def test_motion_distortion_driving_at_a_wall_ahead(limits):
    v, x = 4.0, 14.0
    ti = UST.spin_time_increment()
    assert ti == pytest.approx(UST.angle_increment / (2 * math.pi * 40.0))
    moving = sim_at(x, v, replace(UST, time_increment=ti), limits).scan()
    still = sim_at(x, v, UST, limits).scan()
    assert moving.time_increment == ti and still.time_increment == 0.0
    idx, a = ahead(moving)
    d0 = 16.5 - (x + 0.275)
    # without distortion every beam is from the stamp's pose
    np.testing.assert_allclose(still.ranges[idx], d0 / np.cos(a[idx]), rtol=0, atol=2e-6)
    # beam i is taken i * ti later, v * i * ti nearer to the wall
    expected = (d0 - v * idx * ti) / np.cos(a[idx])
    np.testing.assert_allclose(moving.ranges[idx], expected, rtol=0, atol=2e-6)
    first, last = idx[0], idx[-1]
    nearer = still.ranges[last] * math.cos(a[last]) - moving.ranges[last] * math.cos(a[last])
    assert nearer == pytest.approx(v * last * ti, abs=2e-6) and nearer > 0.03
    # standing still: distortion changes nothing
    np.testing.assert_array_equal(sim_at(x, 0.0, replace(UST, time_increment=ti), limits).scan().ranges, sim_at(x, 0.0, UST, limits).scan().ranges)


def test_a_turning_car_sees_the_wall_rotate_across_the_scan():
    # kinematic car turning left at yaw rate w: the last beams look from a heading w * t further left
    ti = UST.spin_time_increment()
    sim = sim_at(8.0, 2.0, replace(UST, time_increment=ti))
    sim.state.steering = 0.2
    xs, ys, yaws = sim.beam_poses()
    w = 2.0 * math.tan(0.2) / 0.325
    t = np.arange(UST.beams) * ti
    np.testing.assert_allclose(yaws, w * t, atol=1e-12)
    # the rear axle moves along the arc of radius v / w
    R = 2.0 / w
    rx, ry = xs - 0.275 * np.cos(yaws), ys - 0.275 * np.sin(yaws)
    np.testing.assert_allclose(np.hypot(rx - 8.0, ry - (2.0 + R)), R, atol=1e-9)


def test_dropout_bursts_are_runs_of_nan():
    sim = sim_at(8.0, 0.0, replace(UST, burst_rate=3.0, burst_length=20.0), seed=4)
    runs = []
    for _ in range(50):
        nan = np.isnan(sim.scan().ranges)
        edges = np.diff(np.concatenate([[0], nan.astype(int), [0]]))
        runs += list(np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0])
    assert 50 < len(runs) < 250  # about 3 a scan (some merge or start near the end)
    assert 10 < np.mean(runs) < 30  # mean length about 20 beams
    clean = sim_at(8.0, 0.0, UST).scan().ranges
    assert not np.isnan(clean).any()


def test_frozen_sensor_resends_the_same_stamp_and_blind_sensor_returns_nothing():
    faults = (("frozen", 0.1, 0.1), ("blind", 0.3, 0.05))
    sim = sim_at(8.0, 1.0, replace(UST, faults=faults))
    sim._pending.clear()
    scans = []
    for _ in range(16):
        scans.append(sim.scan())
        sim.advance(1.0, 0.0, 0.025)
    stamps = [round(s.stamp, 6) for s in scans]
    # from 0.1 s to 0.2 s the scan stamped 0.075 is re-sent, ranges and stamp unchanged
    frozen = [s for s in scans if 0.1 - 1e-9 <= s.seq * 0.025 - 0.025 < 0.2 - 1e-9]
    assert len(frozen) == 4 and all(s.stamp == pytest.approx(0.075) for s in frozen)
    assert all(np.array_equal(s.ranges, scans[3].ranges) for s in frozen)
    assert [s.seq for s in scans] == list(range(1, 17))  # the transport counter runs on
    assert stamps[8] == pytest.approx(0.2)  # live again
    assert not np.array_equal(scans[8].ranges, scans[3].ranges)  # the car moved on meanwhile
    blind = [s for s in scans if 0.3 - 1e-9 <= s.stamp < 0.35 - 1e-9]
    assert len(blind) == 2 and all(np.isnan(s.ranges).all() for s in blind)
    assert np.isfinite(scans[14].ranges).any()


def test_returns_nearer_than_range_min_are_minus_inf():
    # a post 4 cm in front of the laser (UST-10LX range_min is 0.06 m); inside the footprint, so it
    # is put there after the start check, as a foot stepping in would be
    from schemas.scenario import Post
    from sim_bridge.obstacles import ObstacleField
    sim = Simulator(GRID, Pose(x=8.0, y=2.0, yaw=0.0), UST)
    sim.obstacles = ObstacleField([Post(x=8.0 + 0.275 + 0.05, y=2.0, radius=0.01)])
    r = sim.scan().ranges
    mid = UST.beams // 2
    assert r[mid] == -np.inf
    assert np.isfinite(r[:100]).all()


def test_datasheet_noise_is_the_accuracy_class():
    p = replace(UST, datasheet_noise=True)
    sim = sim_at(8.0, 0.0, p, seed=3)
    clean = sim_at(8.0, 0.0, UST).scan().ranges.astype(np.float64)
    err = np.concatenate([(sim.scan().ranges - clean)[np.isfinite(clean)] for _ in range(20)])
    assert np.abs(err).max() <= 0.04 + 1e-6
    assert err.std() == pytest.approx(0.02 * 0.93, rel=0.05)  # sigma 20 mm, clipped at 2 sigma
    assert abs(err.mean()) < 1e-3


def test_scenarios_carry_the_options_and_defaults_are_off():
    base = {"map": "generated/straight_corridor", "start": {"x": 1.0, "y": 2.0}}
    p0 = SimParams(**{k: v for k, v in parse_scenario(base).overrides()["sim_bridge"].items() if k in SimParams.model_fields})
    s0 = make_simulator(p0).lidar
    assert (s0.time_increment, s0.datasheet_noise, s0.burst_rate, s0.faults) == (0.0, False, 0.0, ())
    sc = parse_scenario({**base, "lidar": {"motion_distortion": True, "datasheet_noise": True, "burst_rate": 1.5,
                                           "faults": [{"kind": "blind", "at": 2.0, "duration": 0.5}]}})
    p = SimParams(**{k: v for k, v in sc.overrides()["sim_bridge"].items() if k in SimParams.model_fields})
    lidar = make_simulator(p).lidar
    assert lidar.time_increment == pytest.approx(UST.spin_time_increment())
    assert lidar.datasheet_noise and lidar.burst_rate == 1.5 and lidar.faults == (("blind", 2.0, 0.5),)
