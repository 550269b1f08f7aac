"""The car stops whenever it cannot be sure: blind, stale, too-close and changed scans, hostile
safety parameters, and the governor that keeps the speed within what the envelope can stop from.
Scans are built here from the sensor's geometry (REP 117 codes put in by hand), not by the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from schemas import car
from schemas.envelope import ENVELOPE, detection_range
from schemas.messages import LaserScan, Walls
from schemas.params import START_TIME_SETTING, ControllerParams, ParamError, PerceptionParams, SafetyParams
from schemas.scenario import Scenario, scenario_params
from services.controller.autonomy import Autonomy
from services.perception.core import extract_walls
from services.safety.core import SafetyCore, scaled_points
from services.safety.ttc import corridor_distance
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings, open_session

PROFILES = {"ust10lx": (1081, math.radians(270.0), 0.06, 10.0), "mit_sim": (100, 4.71, 0.0, 10.0), "one_deg": (360, math.radians(359.0), 0.1, 12.0)}


def make_scan(ranges, fov: float, range_min: float = 0.06, range_max: float = 10.0, stamp: float = 1.0, seq: int = 1) -> LaserScan:
    n = len(ranges)
    inc = fov / (n - 1) if n > 1 else 0.01
    return LaserScan(stamp=stamp, seq=seq, angle_min=-fov / 2, angle_max=fov / 2, angle_increment=inc,
                     range_min=range_min, range_max=range_max, ranges=np.asarray(ranges, dtype=np.float32))


def corridor(n: int, fov: float, half: float = 0.8, range_max: float = 10.0) -> np.ndarray:
    a = -fov / 2 + np.arange(n) * fov / (n - 1)
    with np.errstate(divide="ignore"):
        r = np.where(np.abs(np.sin(a)) > 1e-9, half / np.abs(np.sin(a)), np.inf)
    r[r > range_max] = np.inf
    return r


def add_post(r: np.ndarray, fov: float, x: float, y: float, radius: float) -> np.ndarray:
    n = len(r)
    a = -fov / 2 + np.arange(n) * fov / (n - 1)
    dx, dy = np.cos(a), np.sin(a)
    b = dx * x + dy * y
    disc = b * b - (x * x + y * y - radius * radius)
    hit = np.where((disc >= 0) & (b > 0), b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    return np.minimum(r, hit)


profile_names = st.sampled_from(sorted(PROFILES))
INVALID = st.sampled_from([math.nan, 0.0, 10.5, 0.01])  # no measurement (0.01 < range_min of two profiles; 10.5 > range_max)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(profile=profile_names, every=st.sampled_from([3, 4, 5, 10, 0]), offset=st.integers(0, 9), code=INVALID, speed=st.floats(0.0, 4.0))
def test_a_mostly_unmeasured_sector_is_a_blind_stop(profile, every, offset, code, speed) -> None:
    """Only every 3rd (or sparser) beam carries a measurement: under half of any sector ahead."""
    n, fov, rmin, rmax = PROFILES[profile]
    if code == 0.01 and rmin < 0.01:
        code = math.nan
    if code == 10.5:
        code = rmax + 0.5  # beyond this sensor's range_max
    r = corridor(n, fov, range_max=rmax)
    keep = np.zeros(n, dtype=bool)
    if every:
        keep[offset % every::every] = True
    r[~keep] = code
    scan = make_scan(r, fov, rmin, rmax)
    status = SafetyCore().update(scan, speed, SafetyParams())
    assert status.stop and "blind" in status.rule, status
    assert status.speed_limit == 0.0
    assert extract_walls(scan, PerceptionParams()).blind


@pytest.mark.parametrize("fill", [math.nan, 0.0, -math.inf])
def test_all_invalid_scans_stop_and_the_controller_stops_commanding(fill) -> None:
    n, fov, rmin, rmax = PROFILES["ust10lx"]
    scan = make_scan(np.full(n, fill), fov, rmin, rmax)
    status = SafetyCore().update(scan, 2.0, SafetyParams())
    assert status.stop and status.speed_limit == 0.0
    walls = extract_walls(scan, PerceptionParams())
    command, state = Autonomy(ControllerParams(speed=2.0)).update(walls, ControllerParams(speed=2.0))
    if fill != -math.inf:
        assert walls.blind
        assert command.speed == 0.0 and state.mode == "blind"


def test_an_empty_scan_and_one_with_no_forward_beam_are_blind() -> None:
    empty = LaserScan(stamp=1.0, angle_min=0.0, angle_max=0.0, angle_increment=0.01, range_min=0.06, range_max=10.0,
                      ranges=np.zeros(0, dtype=np.float32))
    assert SafetyCore().update(empty, 1.0, SafetyParams()).stop
    backwards = LaserScan(stamp=1.0, angle_min=2.0, angle_max=3.0, angle_increment=0.01, range_min=0.06, range_max=10.0,
                          ranges=np.ones(101, dtype=np.float32))
    status = SafetyCore().update(backwards, 1.0, SafetyParams())
    assert status.stop and "blind" in status.rule


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_open_space_is_not_blind_and_the_governor_caps_the_speed_by_what_the_sensor_can_see(profile) -> None:
    n, fov, rmin, rmax = PROFILES[profile]
    scan = make_scan(np.full(n, np.inf), fov, rmin, rmax)
    p = SafetyParams(range_accuracy=ACCURACY[profile])
    status = SafetyCore().update(scan, 4.0, p)
    assert not status.stop
    k = scaled_points(p.ttc_min_points, scan.angle_increment)
    reach = min(rmax, detection_range(scan.angle_increment, k))
    envelope = ENVELOPE.for_sensor(p.range_accuracy, p.sensor_latency)
    assert status.speed_limit == pytest.approx(envelope.max_speed(reach))
    # The goal: 80 % of a perfect stop (no delay, no margin) from the same reach. The
    # 100-beam MIT-sim LiDAR sees a 2 cm post only within 0.42 m, where the reaction time and the
    # margin weigh most: its 1 cm noise (+-2 cm) leaves 82 %; a +-4 cm margin there would leave 78 %.
    assert status.speed_limit >= 0.8 * ENVELOPE.ideal_speed(reach)


ACCURACY = {"ust10lx": 0.04, "mit_sim": 0.02, "one_deg": 0.04}
"""Range accuracy class per test profile, m: the UST-10LX datasheet, 2 sigma of the MIT
simulator's 1 cm noise, and a typical 1-degree LiDAR's."""


def test_the_stopping_margin_is_the_sensors_range_accuracy_plus_a_centimetre() -> None:
    """A better sensor may drive faster in the same open space; every accuracy still plans the stop
    that many centimetres plus one short of what it saw."""
    n, fov, rmin, rmax = PROFILES["mit_sim"]
    scan = make_scan(np.full(n, np.inf), fov, rmin, rmax)
    limits = {a: SafetyCore().update(scan, 4.0, SafetyParams(range_accuracy=a)).speed_limit for a in (0.01, 0.02, 0.04, 0.1)}
    assert limits[0.01] > limits[0.02] > limits[0.04] > limits[0.1] > 0.0
    reach = detection_range(scan.angle_increment, scaled_points(SafetyParams().ttc_min_points, scan.angle_increment))
    for accuracy, limit in limits.items():
        stop = ENVELOPE.stopping_distance(limit) - ENVELOPE.margin  # travel before standstill, no margin
        assert reach - car.LIDAR_TO_FRONT_M - stop == pytest.approx(accuracy + 0.01, abs=1e-9)
    with pytest.raises(ParamError, match="range_accuracy"):
        SafetyParams().merged({"range_accuracy": 0.005})


def test_a_scan_that_arrives_late_slows_the_car_by_exactly_its_delay() -> None:
    """Sensor latency is reaction time: the governed speed is the envelope's with it added, and a
    latency beyond what the stack may be told is refused."""
    n, fov, rmin, rmax = PROFILES["ust10lx"]
    scan = make_scan(np.full(n, np.inf), fov, rmin, rmax)
    limits = {L: SafetyCore().update(scan, 4.0, SafetyParams(sensor_latency=L)).speed_limit for L in (0.0, 0.025, 0.1)}
    assert limits[0.0] > limits[0.025] > limits[0.1] > 0.0
    reach = detection_range(scan.angle_increment, scaled_points(SafetyParams().ttc_min_points, scan.angle_increment))
    for latency, limit in limits.items():
        late = ENVELOPE.for_sensor(ENVELOPE.margin - 0.01, latency)
        assert late.reaction_time == pytest.approx(ENVELOPE.reaction_time + latency)
        assert limit == pytest.approx(late.max_speed(reach))
        assert late.reach_needed(limit) == pytest.approx(reach)
    with pytest.raises(ParamError, match="sensor_latency"):
        SafetyParams().merged({"sensor_latency": 0.2})


def test_a_command_that_drops_faster_than_the_car_brakes_is_judged_at_the_speed_the_car_still_has() -> None:
    """The governor or a law may cut the command from 3 to 0.7 m/s in one scan; the car brakes at
    3.5 m/s^2 from the moment the new command reaches it. Safety judges each scan at the fastest the
    car can still be going, so a post the told speed could stop for, but the real one cannot, is a stop."""
    n, fov, rmin, rmax = PROFILES["ust10lx"]
    period = 1.0 / 40.0
    core = SafetyCore()
    told = [3.0, 3.0, 0.7, 0.7, 0.7, 0.7]
    bounds = [core.speed_bound(1.0 + k * period, v, ENVELOPE) for k, v in enumerate(told)]
    lag = ENVELOPE.latency + ENVELOPE.processing
    for k, bound in enumerate(bounds[2:], start=2):
        assert bound == pytest.approx(max(0.7, 3.0 - ENVELOPE.decel * max(0.0, (k - 1) * period - lag)))
    assert bounds[2] == pytest.approx(3.0) and bounds[-1] < 3.0
    # A wall 1.2 m ahead: no stop at 0.7 m/s from standstill, a stop right after 3 m/s was told.
    wall = 1.2
    assert ENVELOPE.reach_needed(0.7) < wall - 0.2 < wall < ENVELOPE.reach_needed(2.9)
    a = -fov / 2 + np.arange(n) * fov / (n - 1)
    ranges = np.where(np.abs(a) < math.radians(60.0), wall / np.cos(a), np.inf)
    calm = SafetyCore()
    assert not calm.update(make_scan(ranges, fov, rmin, rmax, stamp=1.0, seq=1), 0.7, SafetyParams()).stop
    braking = SafetyCore()
    braking.update(make_scan(np.full(n, np.inf), fov, rmin, rmax, stamp=1.0, seq=1), 3.0, SafetyParams())
    status = braking.update(make_scan(ranges, fov, rmin, rmax, stamp=1.0 + period, seq=2), 0.7, SafetyParams())
    assert status.stop and "at 3.00 m/s" in status.reason, status.reason
    # A clock that went back starts afresh: the told speed again.
    assert braking.speed_bound(0.5, 0.7, ENVELOPE) == pytest.approx(0.7)


@pytest.mark.parametrize(("lidar", "accuracy"), [({}, 0.04), ({"profile": "mit_sim"}, 0.02),
                                                 ({"noise_std": 0.05}, 0.1), ({"profile": "mit_sim", "noise_std": 0.0}, 0.01)])
@pytest.mark.parametrize("latency", [0.0, 0.03])
def test_a_scenario_tells_safety_the_accuracy_and_delay_of_its_simulated_sensor(lidar, accuracy, latency) -> None:
    scenario = Scenario.model_validate({"map": "x.yaml", "start": {"x": 0.0, "y": 0.0}, "lidar": {**lidar, "latency": latency}})
    over = scenario_params(scenario)
    values = over["safety"]
    assert values["range_accuracy"] == pytest.approx(accuracy) and values["sensor_latency"] == latency
    assert over["sim_bridge"]["lidar_latency"] == latency
    p = SafetyParams().merged(values)
    assert (p.range_accuracy, p.sensor_latency) == (pytest.approx(accuracy), latency)


def test_a_running_safety_service_refuses_to_change_its_sensor_facts() -> None:
    """The accuracy and delay it plans its stops with are start-time settings (SECURITY.md): refused live from anyone,
    nothing changes; the same value sent back, and any other change, are accepted."""
    session = open_session(ZenohSettings(connect=[], listen=[]))
    node = Node("safety", ZenohSettings(connect=[], listen=[]), SafetyParams(), session=session)
    try:
        with pytest.raises(ParamError, match=f"{START_TIME_SETTING}.*--set safety.range_accuracy"):
            node.set_params({"range_accuracy": 0.02})
        with pytest.raises(ParamError, match=f"sensor_latency: {START_TIME_SETTING}"):
            node.set_params({"sensor_latency": 0.05, "hold_time": 1.0})
        assert node.params == SafetyParams()
        assert node.set_params({"range_accuracy": SafetyParams().range_accuracy, "hold_time": 1.0}).hold_time == 1.0
    finally:
        node.close()
        session.close()


@settings(max_examples=80, deadline=None)
@given(profile=profile_names, index=st.floats(-0.9, 0.9), speed=st.floats(0.0, 4.0))
def test_any_minus_inf_ahead_is_a_stop(profile, index, speed) -> None:
    n, fov, rmin, rmax = PROFILES[profile]
    r = corridor(n, fov, range_max=rmax)
    a = -fov / 2 + np.arange(n) * fov / (n - 1)
    front = np.flatnonzero(np.abs(a) < math.pi / 2 - 1e-6)
    r[front[int((index + 1) / 2 * (len(front) - 1))]] = -np.inf
    status = SafetyCore().update(make_scan(r, fov, rmin, rmax), speed, SafetyParams())
    assert status.stop and "too_close" in status.rule and status.speed_limit == 0.0


@settings(max_examples=200, deadline=None)
@given(profile=profile_names, x=st.floats(0.3, 9.0), y=st.floats(-0.1, 0.1), speed=st.floats(0.0, 4.0),
       method=st.sampled_from(["box", "ttc", "box+ttc"]), rule=st.sampled_from(["turn", "friction"]))
# found by hypothesis in a full run: one MIT-sim beam hits the post 0.30 m ahead, and the arc that
# passes that hit by the half width still meets the post (it lies partly between two beams)
@example(profile="mit_sim", x=0.3046875, y=0.078125, speed=1.0, method="ttc", rule="turn")
def test_a_2cm_post_in_the_path_is_a_stop_or_the_governor_slows_for_it(profile, x, y, speed, method, rule) -> None:
    """Never a speed the envelope cannot stop from before the post: either the core stops, or
    its speed limit stops the car short of the post's near side (what the governor promises)."""
    n, fov, rmin, rmax = PROFILES[profile]
    r = add_post(corridor(n, fov, 1.0, rmax), fov, x, y, 0.01)
    p = SafetyParams(method=method, rule=rule)
    # The car is at most as fast as the governor lets it be where nothing is in sight (a post the
    # sensor cannot resolve yet is exactly what that cap is for).
    open_cap = SafetyCore().update(make_scan(corridor(n, fov, 1.0, rmax), fov, rmin, rmax), 0.0, p).speed_limit
    speed = min(speed, open_cap)
    status = SafetyCore().update(make_scan(r, fov, rmin, rmax), speed, p)
    if status.stop:
        return
    # Beams sample the post's surface: the nearest hit may be up to its radius behind its nearest
    # point, so the bound is its centre; the envelope's 5 cm margin is left beyond that.
    assert ENVELOPE.reach_needed(status.speed_limit) <= x + 1e-6, status
    if ENVELOPE.reach_needed(speed) > x and not _an_arc_within_reach_clears(x, y, 0.01 + 0.14, speed):
        pytest.fail(f"{speed} m/s cannot stop before a post {x:.2f} m ahead nor swerve round it, and safety did not stop: {status}")


def _an_arc_within_reach_clears(x: float, y: float, clearance: float, speed: float) -> bool:
    """Independent geometry: does some steering the wheels reach within the reaction time keep the
    LiDAR's path (sampled every cm up to the stopping distance) ``clearance`` away from (x, y)?"""
    swing = car.MAX_STEERING_RATE_RADPS * ENVELOPE.reaction_time
    for steer in np.linspace(-swing, swing, 9):
        kappa = math.tan(steer) / car.WHEELBASE_M
        s = np.arange(0.0, ENVELOPE.reach_needed(speed) + ENVELOPE.scan_period * speed, 0.01)
        # Rear axle on a circle from the origin heading +x; the LiDAR sits l ahead of it.
        yaw = kappa * s
        if abs(kappa) < 1e-9:
            ax, ay = s, np.zeros_like(s)
        else:
            ax, ay = np.sin(yaw) / kappa, (1 - np.cos(yaw)) / kappa
        lx = ax + car.LIDAR_X_OFFSET_M * np.cos(yaw) - car.LIDAR_X_OFFSET_M
        ly = ay + car.LIDAR_X_OFFSET_M * np.sin(yaw)
        if np.hypot(lx - x, ly - y).min() > clearance:
            return True
    return False


def test_the_same_scan_again_gets_the_same_answer_but_a_frozen_stamp_is_stale() -> None:
    n, fov, rmin, rmax = PROFILES["ust10lx"]
    r = corridor(n, fov)
    core, p = SafetyCore(), SafetyParams()
    first = core.update(make_scan(r, fov, stamp=1.0, seq=1), 1.0, p)
    assert not first.stop
    assert core.update(make_scan(r, fov, stamp=1.0, seq=1), 1.0, p) is first  # a lockstep re-send
    frozen = core.update(make_scan(r, fov, stamp=1.0, seq=2), 1.0, p)  # a driver re-sending one scan
    assert frozen.stop and "stale" in frozen.rule and "did not advance" in frozen.reason
    assert frozen.speed_limit == 0.0
    assert core.update(make_scan(r, fov, stamp=1.0, seq=3), 1.0, p).stop


def test_a_scan_geometry_that_changes_mid_run_is_a_stop() -> None:
    core, p = SafetyCore(), SafetyParams()
    n, fov, rmin, rmax = PROFILES["ust10lx"]
    assert not core.update(make_scan(corridor(n, fov), fov, stamp=1.0, seq=1), 1.0, p).stop
    m, fov2, _, _ = PROFILES["mit_sim"]
    changed = core.update(make_scan(corridor(m, fov2), fov2, stamp=1.025, seq=2), 1.0, p)
    assert changed.stop and "geometry" in changed.rule


def test_a_stop_never_steers_into_what_it_stops_for() -> None:
    """A law that reads a gap as the wall's end and steers full lock toward the wall: the stop
    brakes on the freest arc, not on that one."""
    n, fov, rmin, rmax = PROFILES["ust10lx"]
    a = -fov / 2 + np.arange(n) * fov / (n - 1)
    # A wall on the left, 0.35 m away, running ahead; open to the front and right.
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(a) > 1e-9, 0.35 / np.sin(a), np.inf)
    r[r > rmax] = np.inf
    scan = make_scan(r, fov, rmin, rmax)
    core = SafetyCore()
    left = car.MAX_STEERING_RAD
    status = core.update(scan, 2.0, SafetyParams(), steering=left)
    assert status.stop
    cmd = core.stop_command(status)
    assert cmd is not None and cmd.speed == 0.0 and cmd.steering_angle < left
    free = lambda s: np.sort(corridor_distance(scan, s, 0.14)[np.isfinite(corridor_distance(scan, s, 0.14))])
    chosen, current = free(cmd.steering_angle), free(left)
    assert (chosen[1] if chosen.size > 1 else math.inf) > (current[1] if current.size > 1 else math.inf)


HOSTILE = st.fixed_dictionaries({}, optional={
    "width": st.floats(-1.0, 3.0), "margin": st.floats(-1.0, 1.0), "c": st.floats(-1.0, 2.0), "mu": st.floats(-1.0, 3.0),
    "min_length": st.floats(-1.0, 5.0), "threshold": st.floats(-0.5, 1.5), "box_min_points": st.integers(-5, 2000),
    "hold_time": st.floats(-1.0, 20.0), "scan_timeout": st.floats(-1.0, 20.0), "method": st.sampled_from(["box", "ttc", "box+ttc", "none"]),
    "ttc_threshold": st.floats(-1.0, 10.0), "ttc_min_points": st.integers(-5, 500), "min_valid_share": st.floats(-0.5, 1.5),
    "rule": st.sampled_from(["turn", "friction", "off"]), "max_steering": st.floats(-1.0, 2.0), "wheelbase": st.floats(-1.0, 3.0),
    "range_accuracy": st.floats(-1.0, 1.0),
})


@settings(max_examples=200, deadline=None)
@given(change=HOSTILE, speed=st.floats(0.0, 4.0), x=st.floats(0.3, 1.5))
def test_any_accepted_safety_parameters_still_stop_for_a_2cm_post(change, speed, x) -> None:
    """Every value the model accepts can still stop the car; every value it refuses leaves the
    parameters as they were."""
    before = SafetyParams()
    try:
        p = before.merged(change)
    except ParamError as exc:
        assert str(exc)
        assert before == SafetyParams()
        return
    n, fov, rmin, rmax = PROFILES["ust10lx"]
    r = add_post(corridor(n, fov, 1.0), fov, x, 0.0, 0.01)
    status = SafetyCore().update(make_scan(r, fov, rmin, rmax), speed, p)
    assert status.stop or ENVELOPE.for_sensor(p.range_accuracy, p.sensor_latency).reach_needed(status.speed_limit) <= x + 1e-6, (change, status)


def test_the_controller_restarts_its_law_after_a_gap_longer_than_walls_timeout() -> None:
    p = ControllerParams(walls_timeout=0.25)
    core = Autonomy(p)
    walls = Walls(stamp=1.0, seq=1)
    core.update(walls, p)
    core.update(walls.model_copy(update={"stamp": 1.025, "seq": 2}), p)
    assert core.resets == 0
    core.update(walls.model_copy(update={"stamp": 1.6, "seq": 3}), p)  # 0.575 s gap
    assert core.resets == 1


def test_a_frozen_scan_stream_stops_the_car_across_processes(stack_factory) -> None:
    """Safety and the mux as processes; this test is the driver. Fresh scans and an autonomy
    command let the car drive; the same scan re-sent with new sequence numbers (a frozen driver)
    stops it within 0.5 s, and drive/out says zero for as long as the stamps stand still."""
    import threading
    import time

    from schemas.messages import DriveCommand
    from schemas.topics import DRIVE_AUTONOMY, DRIVE_OUT, SCAN
    from tests.conftest import wait_for

    stack = stack_factory(names=["safety", "mux"])
    out = stack.client.tap(DRIVE_OUT)
    scans, drive = stack.client.publisher(SCAN), stack.client.publisher(DRIVE_AUTONOMY)
    n, fov, rmin, rmax = PROFILES["ust10lx"]
    ranges = corridor(n, fov, 1.0)
    state = {"stamp": 1.0, "seq": 0, "frozen": False, "stop": False}

    def drive_loop() -> None:
        while not state["stop"]:
            state["seq"] += 1
            if not state["frozen"]:
                state["stamp"] += 0.025
            scans(make_scan(ranges, fov, rmin, rmax, stamp=state["stamp"], seq=state["seq"]))
            drive(DriveCommand(stamp=state["stamp"], seq=state["seq"], source="autonomy", speed=1.0))
            time.sleep(0.025)

    thread = threading.Thread(target=drive_loop, daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: out.latest is not None and out.latest.speed == 1.0, timeout=15), "the car never drove"
        state["frozen"] = True
        frozen_at = time.monotonic()
        stopped = wait_for(lambda: next((t for t, m in list(out.samples) if t > frozen_at and m.speed == 0.0), None), timeout=2.0)
        assert stopped is not None and stopped - frozen_at <= 0.5, "a frozen scan stream kept the car driving"
        time.sleep(1.0)
        later = [m for t, m in list(out.samples) if t > stopped + 0.1]
        assert later and all(m.speed == 0.0 for m in later), "drive/out went non-zero on frozen scans"
    finally:
        state["stop"] = True
        thread.join(timeout=2)
