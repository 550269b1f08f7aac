"""Faults across processes: a dead service leads to a stopped car, never a stale command; the
launcher restarts it and the loop resumes; a slow service skips stale scans instead of queueing.

Every number asserted here is a line of RELIABILITY.md. The simulator brakes as the car does
(tests/stopping.py): each stop is measured on ground truth from the stop command reaching the car
to standstill, and must match the braking model."""

from __future__ import annotations

import os
import signal
import time

import pytest

from schemas.params import ControllerParams
from schemas.topics import DRIVE_OUT, SCAN, TRUTH, WALLS
from tests.conftest import CONTROL_PATH, wait_for
from tests.stopping import PERIOD, braking_distance, measure_stop

AUTONOMY_TIMEOUT = 0.2  # MuxParams default
BRIDGE_TIMEOUT = 0.25  # SimParams.command_timeout
SAFETY_WATCHDOG = 0.25  # MuxParams.safety_watchdog
SPEED = ControllerParams().speed  # what the live stack drives at (1 m/s)

# The relevant timeout for each service on the control path: the stop command reaches the car
# within twice it; then the car brakes (tests/stopping.py).
RELEVANT_TIMEOUT = {"perception": AUTONOMY_TIMEOUT, "controller": AUTONOMY_TIMEOUT, "mux": BRIDGE_TIMEOUT}
STOP_SOURCE = {"perception": {"none"}, "controller": {"none"}, "mux": {"timeout"}}
"""Who stops the car: the mux with no live input ('none'), or the bridge itself ('timeout')."""
RESTART_S = 1.0
"""The launcher restarts a dead service within this (back-off 0.5 s, reconciled every 0.1 s)."""
RESUME_S = 12.0
"""The car drives again within this of the kill (the restarted process imports numpy, numba and
zenoh, loads its caches and meets its peers; measured 3.8-8.5 s on the 2-core machine at load
averages of 7-14)."""


@pytest.mark.parametrize("victim", ["perception", "controller", "mux"])
def test_sigkill_on_the_control_path_stops_the_car_then_resumes(stack_factory, victim):
    stack = stack_factory()
    truth = stack.client.tap(TRUTH)
    assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.9 * SPEED, timeout=30), "car never drove"
    old_pid = stack.launcher.pid(victim)
    os.kill(old_pid, signal.SIGKILL)
    killed = time.monotonic()
    stop = wait_for(lambda: measure_stop(truth, killed, STOP_SOURCE[victim]), timeout=3.0)
    assert stop is not None, f"the car kept moving after {victim} died"
    limit = 2 * RELEVANT_TIMEOUT[victim]
    assert stop.decided_at - killed <= limit, f"the stop reached the car {stop.decided_at - killed:.3f} s after {victim} died (limit {limit} s)"
    stop.check()
    assert stop.speed > 0.9 * SPEED, f"the car was at {stop.speed:.2f} m/s, not driving, when the stop came"
    restarted = wait_for(lambda: time.monotonic() if stack.launcher.pid(victim) not in (None, old_pid) else None, timeout=RESTART_S)
    assert restarted is not None and restarted - killed <= RESTART_S, f"{victim} not restarted within {RESTART_S} s"
    resumed = wait_for(lambda: next((t for t, m in list(truth.samples) if t > stop.stopped_at and m.speed > 0.5), None),
                       timeout=RESUME_S)
    assert resumed is not None and resumed - killed <= RESUME_S, f"the loop did not resume within {RESUME_S} s after {victim} died"
    print(f"{victim}: stop at the car {stop.decided_at - killed:.3f} s, braked {stop.time:.3f} s over {stop.distance:.3f} m "
          f"from {stop.speed:.2f} m/s, drove again {resumed - killed:.2f} s after the kill")
    assert not truth.latest.collision


def test_dashboard_death_does_not_disturb_the_car(stack_factory):
    from tests.conftest import free_port

    stack = stack_factory(names=[*CONTROL_PATH, "dashboard"], overrides={"dashboard": {"port": free_port()}})
    truth = stack.client.tap(TRUTH)
    assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.9 * SPEED, timeout=30)
    old_pid = stack.launcher.pid("dashboard")
    os.kill(old_pid, signal.SIGKILL)
    killed = time.monotonic()
    restarted = wait_for(lambda: time.monotonic() if stack.launcher.pid("dashboard") not in (None, old_pid) else None, timeout=RESTART_S)
    assert restarted is not None and restarted - killed <= RESTART_S, f"the dashboard was not restarted within {RESTART_S} s"
    time.sleep(max(0.0, killed + 2.0 - time.monotonic()))
    after = [m for t, m in list(truth.samples) if t > killed]
    assert len(after) >= 2.0 / PERIOD / 2, f"only {len(after)} ground truths in 2 s"
    slow = [round(m.speed, 2) for m in after if m.speed < 0.9 * SPEED]
    assert not slow, f"the car slowed below 90 % of {SPEED} m/s when the dashboard died: {slow[:5]}"


def test_a_slow_perception_skips_stale_scans_and_stays_fresh(stack_factory):
    # Perception spends 0.1 s per scan (10 Hz) while scans come at 40 Hz.
    stack = stack_factory(extra_env={"WF_FAULT_DELAY_PERCEPTION": "0.1"})
    scans = stack.client.tap(SCAN)
    walls = stack.client.tap(WALLS)
    assert wait_for(lambda: len(walls.samples) > 30, timeout=40), "perception produced no walls"
    # Freshness: each Walls message answers a scan at most a few scans old when it arrives,
    # and the lag does not grow over time (a queue would grow without bound).
    lags = []
    for received, w in list(walls.samples)[5:]:
        newest = max((s.seq for t, s in list(scans.samples) if t <= received), default=None)
        if newest is not None:
            lags.append(newest - w.seq)
    assert lags and max(lags) <= 8, f"perception fell behind by up to {max(lags)} scans"
    first, last = lags[: len(lags) // 3], lags[-(len(lags) // 3):]
    assert sum(last) / len(last) <= sum(first) / len(first) + 2, "lag grows: scans are being queued"
    health = stack.client.health(wait=1.5)["perception"]
    assert health.dropped > 0, "health does not report the skipped scans"
    assert 5.0 <= health.rate_hz <= 45.0


def test_with_perception_dead_safety_still_stops_the_car_before_an_obstacle(stack_factory):
    """No perception, no controller: a blind planner (this test) keeps commanding 1 m/s straight at
    a brick. Safety reads raw scans, so it stops the car before the brick, with no collision."""
    from schemas import DriveCommand
    from schemas.topics import DRIVE_AUTONOMY

    brick_x = 6.0
    sim = {"map": "generated/straight_corridor", "start_x": 1.5, "start_y": 2.4, "start_yaw": 0.0,
           "obstacles": [{"kind": "box", "name": "brick", "x": brick_x, "y": 2.4, "yaw": 1.5708, "length": 0.2, "width": 0.1}]}
    stack = stack_factory(names=["sim_bridge", "safety", "mux"], overrides={"sim_bridge": sim})
    truth = stack.client.tap(TRUTH)
    planner = stack.client.publisher(DRIVE_AUTONOMY)
    deadline = time.monotonic() + 30
    seq = 0
    while time.monotonic() < deadline:
        seq += 1
        planner(DriveCommand(stamp=seq * 0.025, seq=seq, source="autonomy", speed=1.0, steering_angle=0.0))
        latest = truth.latest
        if latest is not None and latest.collision:
            break
        # Stopped for a second after having driven: safety holds it.
        recent = [m for t, m in list(truth.samples) if t > time.monotonic() - 1.0]
        if latest is not None and latest.pose.x > 2.5 and recent and all(m.speed == 0.0 for m in recent):
            break
        time.sleep(0.025)
    final = truth.latest
    assert final is not None and final.pose.x > 2.5, "the car never drove toward the brick"
    assert not final.collision, f"hit {final.collision_with}"
    assert final.speed == 0.0, "the car was not stopped"
    front = final.pose.x + 0.325 + 0.1125
    assert front < brick_x - 0.05, f"stopped with its front at {front:.2f} m, the brick is at {brick_x} m"
    assert final.command_source == "safety"
    stop = measure_stop(truth, 0.0, {"safety"}, moving=0.5)
    assert stop is not None and stop.speed > 0.9, "safety's stop did not come while the car drove at 1 m/s"
    stop.check()
    print(f"brick: braked {stop.time:.3f} s over {stop.distance:.3f} m from {stop.speed:.2f} m/s, front {brick_x - front:.3f} m short")


def test_sigkill_of_safety_stops_the_car_until_it_is_back(stack_factory):
    """A car must not drive unprotected: the mux lets autonomy out only while safety's status is
    fresh (MuxParams.safety_watchdog, 0.25 s), so a dead safety service means zero speed."""
    stack = stack_factory()
    truth = stack.client.tap(TRUTH)
    drive = stack.client.tap(DRIVE_OUT)
    assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.9 * SPEED, timeout=30), "car never drove"
    old_pid = stack.launcher.pid("safety")
    os.kill(old_pid, signal.SIGKILL)
    killed = time.monotonic()
    stop = wait_for(lambda: measure_stop(truth, killed, {"no_safety"}), timeout=3.0)
    assert stop is not None, "the car kept driving without its safety controller"
    assert stop.decided_at - killed <= 2 * SAFETY_WATCHDOG, f"the stop reached the car {stop.decided_at - killed:.3f} s after safety died"
    stop.check()
    assert any(t > killed and m.source == "no_safety" for t, m in list(drive.samples))
    # nothing but zero speed until safety is back
    restarted = wait_for(lambda: time.monotonic() if stack.launcher.pid("safety") not in (None, old_pid) else None, timeout=RESTART_S)
    assert restarted is not None and restarted - killed <= RESTART_S, f"safety not restarted within {RESTART_S} s"
    resumed = wait_for(lambda: next((t for t, m in list(truth.samples) if t > stop.stopped_at and m.speed > 0.5), None), timeout=RESUME_S)
    assert resumed is not None and resumed - killed <= RESUME_S, f"the loop did not resume within {RESUME_S} s after safety died"
    unprotected = [m for t, m in list(drive.samples) if stop.decided_at < t < resumed - 0.5 and m.speed != 0.0]
    assert not unprotected, f"{len(unprotected)} non-zero commands while safety was dead or starting"
    print(f"safety: stop at the car {stop.decided_at - killed:.3f} s, braked {stop.time:.3f} s over {stop.distance:.3f} m, "
          f"drove again {resumed - killed:.2f} s after the kill")


def test_an_absurd_drive_command_on_any_topic_never_stops_the_simulator(stack_factory):
    """A peer puts DriveCommand(speed=1e308) on every drive topic (raw bytes: our own models refuse
    to build it), then a physical but absurd 100 m/s, pi/2 rad. The codec refuses the first with the
    reason and counts it; the second is clipped by the simulator to the car's limits before any
    sub-step is sized. Scans and ground truth keep coming at the sensor rate."""
    import struct

    from schemas import car
    from schemas.codec import MAGIC, SCHEMA_VERSION, encode
    from schemas.messages import DriveCommand
    from schemas.topics import DRIVE_INPUTS

    stack = stack_factory(names=["sim_bridge", "safety", "mux"])
    scans, truth = stack.client.tap(SCAN), stack.client.tap(TRUTH)
    assert wait_for(lambda: len(scans.samples) > 10, timeout=30), "no scans"
    absurd = (struct.pack("<2sBB", MAGIC, SCHEMA_VERSION, 3) + struct.pack("<dQddddd", 1.0, 1, 1e308, 1e308, 0.0, 0.0, 0.0)
              + struct.pack("<H", 8) + b"autonomy")
    physical = encode(DriveCommand(stamp=1.0, seq=1, source="autonomy", speed=100.0, steering_angle=1.5707))
    topics = [DRIVE_OUT, *DRIVE_INPUTS.values()]
    sent = time.monotonic()
    for payload in (absurd, physical):
        for topic in topics:
            stack.client.publisher_raw(topic)(payload)
        time.sleep(0.3)  # latest wins: a later payload on a topic would replace this one unread
    time.sleep(1.4)
    after = [s.seq for t, s in list(scans.samples) if t > sent]
    assert len(after) >= 0.75 * 2.0 / PERIOD and after == sorted(after), f"{len(after)} scans in the 2 s after the commands"
    truths = [m for t, m in list(truth.samples) if t > sent]
    assert truths and max(abs(m.speed) for m in truths) <= car.MAX_SPEED_MPS
    assert max(abs(m.steering_angle) for m in truths) <= car.MAX_STEERING_RAD
    health = stack.client.health(wait=1.5)
    assert health["sim_bridge"].rejected >= 1 and "speed is 1e+308" in health["sim_bridge"].last_error, health["sim_bridge"]
    assert health["mux"].rejected >= 1, health["mux"]
    assert wait_for(lambda: len(stack.client.alive()) >= 3, timeout=2), "a service died"
