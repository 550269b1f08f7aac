"""Faults across processes: a dead service leads to a stopped car, never a stale command; the
launcher restarts it and the loop resumes; a slow service skips stale scans instead of queueing."""

from __future__ import annotations

import os
import signal
import time

import pytest

from schemas.topics import DRIVE_OUT, SCAN, TRUTH, WALLS
from tests.conftest import CONTROL_PATH, wait_for

AUTONOMY_TIMEOUT = 0.2  # MuxParams default
BRIDGE_TIMEOUT = 0.25  # SimParams.command_timeout

# The relevant timeout for each service on the control path: the car must be stopped within twice it.
RELEVANT_TIMEOUT = {"perception": AUTONOMY_TIMEOUT, "controller": AUTONOMY_TIMEOUT, "mux": BRIDGE_TIMEOUT}


def _first_stop_after(truth_tap, t0: float):
    return next((t for t, m in list(truth_tap.samples) if t > t0 and m.speed == 0.0), None)


@pytest.mark.parametrize("victim", ["perception", "controller", "mux"])
def test_sigkill_on_the_control_path_stops_the_car_then_resumes(stack_factory, victim):
    stack = stack_factory()
    truth = stack.client.tap(TRUTH)
    assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.5, timeout=30), "car never drove"
    old_pid = stack.launcher.pid(victim)
    os.kill(old_pid, signal.SIGKILL)
    killed = time.monotonic()
    stopped = wait_for(lambda: _first_stop_after(truth, killed), timeout=3.0)
    assert stopped is not None, f"the car kept moving after {victim} died"
    limit = 2 * RELEVANT_TIMEOUT[victim]
    assert stopped - killed <= limit, f"stopped {stopped - killed:.3f} s after {victim} died (limit {limit} s)"
    assert wait_for(lambda: stack.launcher.pid(victim) not in (None, old_pid), timeout=10), "not restarted"
    resumed = wait_for(lambda: next((m for t, m in list(truth.samples) if t > stopped and m.speed > 0.5), None), timeout=30)
    assert resumed is not None, f"the loop did not resume after {victim} restarted"
    assert not truth.latest.collision


def test_dashboard_death_does_not_disturb_the_car(stack_factory):
    from tests.conftest import free_port

    stack = stack_factory(names=CONTROL_PATH + ["dashboard"], overrides={"dashboard": {"port": free_port()}})
    truth = stack.client.tap(TRUTH)
    assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.5, timeout=30)
    os.kill(stack.launcher.pid("dashboard"), signal.SIGKILL)
    killed = time.monotonic()
    time.sleep(2.0)
    after = [m for t, m in list(truth.samples) if t > killed]
    assert after and all(m.speed > 0.5 for m in after), "the car slowed or stopped when the dashboard died"
    assert wait_for(lambda: stack.launcher.pid("dashboard") is not None, timeout=10)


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


def test_sigkill_of_safety_stops_the_car_until_it_is_back(stack_factory):
    """A car must not drive unprotected: the mux lets autonomy out only while safety's status is
    fresh (MuxParams.safety_watchdog, 0.25 s), so a dead safety service means zero speed."""
    stack = stack_factory()
    truth = stack.client.tap(TRUTH)
    drive = stack.client.tap(DRIVE_OUT)
    assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.5, timeout=30), "car never drove"
    old_pid = stack.launcher.pid("safety")
    os.kill(old_pid, signal.SIGKILL)
    killed = time.monotonic()
    stopped = wait_for(lambda: _first_stop_after(truth, killed), timeout=3.0)
    assert stopped is not None, "the car kept driving without its safety controller"
    assert stopped - killed <= 2 * 0.25, f"stopped {stopped - killed:.3f} s after safety died"
    assert wait_for(lambda: any(t > killed and m.source == "no_safety" for t, m in list(drive.samples)), timeout=2)
    assert wait_for(lambda: stack.launcher.pid("safety") not in (None, old_pid), timeout=10), "not restarted"
    assert wait_for(lambda: next((m for t, m in list(truth.samples) if t > stopped and m.speed > 0.5), None), timeout=30), \
        "the loop did not resume after safety restarted"
