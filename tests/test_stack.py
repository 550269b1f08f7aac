"""The whole loop across real OS processes over zenoh on loopback."""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from schemas.topics import DRIVE_OUT, TRUTH
from tests.conftest import wait_for

DESIRED = 0.6  # ControllerParams default, the report's distance


def _driving_truths(tap):
    """Ground-truth samples from the first one where the car moves."""
    truths = tap.messages()
    start = next((i for i, t in enumerate(truths) if t.speed > 0.05), None)
    return [] if start is None else truths[start:]


def test_car_follows_straight_wall_across_processes(stack_factory):
    stack = stack_factory()
    truth = stack.client.tap(TRUTH)
    # 10 s of simulated time after the car starts moving.
    assert wait_for(lambda: len(_driving_truths(truth)) and _driving_truths(truth)[-1].stamp - _driving_truths(truth)[0].stamp >= 10.0, timeout=40), \
        "the car never drove 10 s of simulated time"
    run = _driving_truths(truth)
    t0 = run[0].stamp
    settled = [t for t in run if t.stamp - t0 >= 2.0 and t.stamp - t0 <= 10.0]
    assert settled, "no samples after settling"
    errors = np.array([t.wall_distance_left - DESIRED for t in settled])
    assert not any(t.collision for t in run)
    assert np.abs(errors).max() <= 0.15, f"max |error| {np.abs(errors).max():.3f} m"
    travelled = np.hypot(run[-1].pose.x - run[0].pose.x, run[-1].pose.y - run[0].pose.y)
    assert travelled > 5.0, f"car only travelled {travelled:.2f} m"


def test_killing_the_controller_commands_zero_speed_within_half_a_second(stack_factory):
    stack = stack_factory()
    drive = stack.client.tap(DRIVE_OUT)
    assert wait_for(lambda: drive.latest is not None and drive.latest.speed > 0.5, timeout=30), "car never drove"
    pid = stack.launcher.pid("controller")
    os.kill(pid, signal.SIGKILL)
    killed = time.monotonic()
    stopped = wait_for(
        lambda: next((t for t, m in list(drive.samples) if t > killed and m.speed == 0.0), None), timeout=2.0
    )
    assert stopped is not None, "no zero-speed command after the controller died"
    assert stopped - killed <= 0.5, f"zero speed only after {stopped - killed:.3f} s"
    # The launcher restarts it (back-off 0.5 s) and the loop resumes.
    restarted = wait_for(lambda: time.monotonic() if stack.launcher.pid("controller") not in (None, pid) else None, timeout=1.0)
    assert restarted is not None and restarted - killed <= 1.0, "the controller was not restarted within 1 s"
    assert wait_for(lambda: drive.latest is not None and drive.latest.speed > 0.5 and drive.latest.source == "autonomy",
                    timeout=killed + 12.0 - time.monotonic()), "the loop did not resume within 12 s of the kill"
    # Every command from the stop until the restarted controller drives is zero: never a stale
    # command, and nothing non-zero before the new process exists.
    moving = [(t, m) for t, m in list(drive.samples) if t >= stopped and m.speed != 0.0]
    first = moving[0]
    assert first[0] > restarted and first[1].source == "autonomy", (first[0] - restarted, first[1])
    zeros = [m for t, m in list(drive.samples) if stopped <= t < first[0]]
    assert len(zeros) >= 50 * (first[0] - stopped) * 0.5, f"only {len(zeros)} commands while the controller was away"


def test_parameters_change_live_and_bad_values_are_refused_with_a_reason(stack_factory):
    stack = stack_factory(names=["controller"])
    reply = stack.client.set_params("controller", {"speed": 99})
    assert not reply.ok and "speed" in reply.reason and "less than or equal" in reply.reason
    assert stack.client.get_params("controller").values["speed"] == 1.0  # last good value kept
    reply = stack.client.set_params("controller", {"speed": 1.5, "side": "right"})
    assert reply.ok and reply.values["speed"] == 1.5 and reply.values["side"] == "right"
    assert stack.client.get_params("controller").values["side"] == "right"
    reply = stack.client.set_params("controller", {"no_such_gain": 1})
    assert not reply.ok and "no_such_gain" in reply.reason


def test_a_start_pose_inside_a_wall_is_refused_with_the_reason(stack_factory):
    stack = stack_factory(names=["sim_bridge"])
    before = stack.client.get_params("sim_bridge").values
    reply = stack.client.set_params("sim_bridge", {"start_x": -26.0 + 0.025, "start_y": -11.0 + 0.025})  # the map's corner cell
    assert not reply.ok and "inside" in reply.reason, reply.reason
    assert stack.client.get_params("sim_bridge").values == before
    reply = stack.client.set_params("sim_bridge", {"map": "no_such_map"})
    assert not reply.ok and "no map named" in reply.reason, reply.reason
