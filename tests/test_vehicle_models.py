"""The single-track dynamic model (f1tenth profile) against its analytic steady state, a step steer,
the kinematic bicycle at low speed, and how scenarios select it; the kinematic default unchanged."""

import math

import pytest

from schemas.params import SimParams
from schemas.scenario import ScenarioError, parse_scenario
from sim_bridge.simulator import make_simulator
from sim_bridge.vehicle import VehicleLimits, VehicleState, limits_for, step

ST = limits_for("f1tenth", "single_track")
T = ST.tyres
L = T.lf + T.lr


def drive(state, limits, speed, steering, seconds, dt=0.025):
    out = [state]
    for _ in range(int(round(seconds / dt))):
        state = step(state, speed, steering, dt, limits)
        out.append(state)
    return out


def test_f1tenth_profile_carries_the_published_parameters():
    assert (T.mu, T.C_Sf, T.C_Sr, T.lf, T.lr, T.h, T.m, T.I, T.v_switch) == (1.0489, 4.718, 5.4562, 0.15875, 0.17145, 0.074, 3.74, 0.04712, 7.319)
    assert (ST.max_steering, ST.max_steering_rate, ST.max_speed, ST.max_reverse, ST.max_accel) == (0.4189, 3.2, 20.0, 5.0, 9.51)
    assert limits_for() == VehicleLimits()  # the racecar profile is the old default car exactly
    with pytest.raises(ValueError, match="tyre data"):
        limits_for("racecar", "single_track")


@pytest.mark.parametrize("v", [1.0, 3.0, 5.0, 7.0])
def test_steady_state_cornering_matches_the_understeer_gradient(v):
    delta = 0.02
    s = drive(VehicleState(0.0, 0.0, 0.0, speed=v), ST, v, delta, 3.0)[-1]
    K = T.understeer_gradient()
    assert K == pytest.approx((1 / 4.718 - 1 / 5.4562) / (1.0489 * 9.81))
    assert K > 0  # this car understeers
    r_ss = v * delta / (L + K * v * v)
    assert s.speed == pytest.approx(v)
    assert s.yaw_rate == pytest.approx(r_ss, rel=1e-4)
    assert s.speed * s.yaw_rate == pytest.approx(v * r_ss, rel=1e-4)  # lateral acceleration
    # rear slip angle carries the rear axle's share of m v r: beta = lr r / v - v r / (mu C_Sr g)
    beta_ss = T.lr * r_ss / v - v * r_ss / (T.mu * T.C_Sr * 9.81)
    assert s.slip == pytest.approx(beta_ss, rel=1e-3)
    # and it turns less than the kinematic car would (v tan(delta) / l), more so the faster
    assert s.yaw_rate < v * math.tan(delta) / L * (1 - 0.8 * K * v * v / (L + K * v * v))


def test_step_steer_rises_to_the_steady_state_without_blowing_up():
    v, delta = 4.0, 0.05
    states = drive(VehicleState(0.0, 0.0, 0.0, speed=v), ST, v, delta, 2.0, dt=0.005)
    r = [s.yaw_rate for s in states]
    r_ss = v * delta / (L + T.understeer_gradient() * v * v)
    assert r[0] == 0.0 and all(math.isfinite(x) for x in r)
    assert r[-1] == pytest.approx(r_ss, rel=1e-3)
    assert max(r) < 1.2 * r_ss  # bounded overshoot
    t90 = next(i for i, x in enumerate(r) if x >= 0.9 * r_ss) * 0.005
    assert 0.0 < t90 < 0.3  # rises within the steering ramp (0.05 / 3.2 s) plus the tyre lag
    assert min(r[1:]) >= 0.0  # no wrong-way response


def test_below_half_a_metre_per_second_it_is_the_kinematic_bicycle_exactly():
    """Kinematic single track about the CG == the rear-axle bicycle driven at v cos(beta),
    beta = atan(lr tan(delta) / l): same circle, same yaw, to integration error."""
    kin = limits_for("f1tenth", "kinematic")
    v = 0.3
    for steering in (0.0, 0.15, -0.3, 0.4):
        beta = math.atan(T.lr * math.tan(steering) / L)
        a = drive(VehicleState(1.0, 2.0, 0.5, speed=v * math.cos(beta), steering=steering), kin, v * math.cos(beta), steering, 4.0)[-1]
        b = drive(VehicleState(1.0, 2.0, 0.5, speed=v, steering=steering), ST, v, steering, 4.0)[-1]
        assert math.hypot(a.x - b.x, a.y - b.y) < 1e-6
        assert abs(a.yaw - b.yaw) < 1e-6


def test_just_above_the_switch_the_dynamic_model_stays_near_the_kinematic_one():
    """At 0.6 m/s (dynamic branch) the tyres barely slip: small angles drive the kinematic path
    to within 1.5 % of the distance driven (linear tyres use delta, not tan(delta); understeer
    K v^2 / l is 0.3 %)."""
    kin = limits_for("f1tenth", "kinematic")
    v = 0.6
    for steering in (0.0, 0.1, -0.15):
        a = drive(VehicleState(1.0, 2.0, 0.5, speed=v), kin, v, steering, 4.0)[-1]
        b = drive(VehicleState(1.0, 2.0, 0.5, speed=v), ST, v, steering, 4.0)[-1]
        assert math.hypot(a.x - b.x, a.y - b.y) < 0.015 * v * 4.0
        assert abs(a.yaw - b.yaw) < 0.03


def test_actuator_limits_apply_to_the_single_track_model():
    # from rest to 5 m/s at most 9.51 m/s^2: 0.25 s gives 2.3775 m/s; steering moves at 3.2 rad/s
    s = drive(VehicleState(0.0, 0.0, 0.0), ST, 5.0, 0.3, 0.25, dt=0.005)[-1]
    assert s.speed == pytest.approx(9.51 * 0.25, rel=1e-6)
    assert s.steering == pytest.approx(0.3)
    s2 = drive(VehicleState(0.0, 0.0, 0.0), ST, 5.0, 0.3, 0.05, dt=0.005)[-1]
    assert s2.steering == pytest.approx(3.2 * 0.05)
    # above v_switch the motor gives less: 8 -> at most 9.51 * 7.319 / 8 m/s^2
    s3 = step(VehicleState(0.0, 0.0, 0.0, speed=8.0), 20.0, 0.0, 0.01, ST)
    assert s3.speed - 8.0 < 9.51 * 7.319 / 8.0 * 0.01 + 1e-9
    assert s3.speed - 8.0 > 0.95 * 9.51 * 7.319 / 8.0 * 0.01
    # braking to a stop
    s4 = drive(VehicleState(0.0, 0.0, 0.0, speed=3.0), ST, 0.0, 0.0, 1.0)[-1]
    assert s4.speed == 0.0


def test_scenarios_and_sim_params_pick_the_model():
    base = {"map": "generated/straight_corridor", "start": {"x": 1.0, "y": 2.0}}
    sc = parse_scenario(dict(base))
    assert (sc.vehicle.model, sc.vehicle.profile, sc.vehicle.max_accel) == ("kinematic", "racecar", 3.5)
    dyn = parse_scenario({**base, "vehicle": {"model": "single_track", "profile": "f1tenth"}})
    assert dyn.vehicle.max_accel == 9.51 and dyn.vehicle.max_steering_rate == 3.2
    with pytest.raises(ScenarioError, match="tyre data"):
        parse_scenario({**base, "vehicle": {"model": "single_track"}})
    sim = dyn.overrides()["sim_bridge"]
    p = SimParams(**{k: v for k, v in sim.items() if k in SimParams.model_fields})
    assert (p.vehicle_model, p.vehicle_profile) == ("single_track", "f1tenth")
    assert make_simulator(p).limits == ST
    with pytest.raises(ValueError, match="tyre data"):
        SimParams(vehicle_model="single_track")
