"""The sim bridge's restarts: the ``reset`` counter (the dashboard's Reset) and ``auto_reset`` (a
demo that keeps driving after safety holds the car or the run ends). The bridge runs in this
process on its own zenoh peer; commands are handed to it as the mux's would arrive."""

from __future__ import annotations

import time

import pytest

from schemas.messages import DriveCommand
from schemas.params import SimParams
from schemas.scenario import EndCondition
from services.runtime.zenoh_config import ZenohSettings
from sim_bridge.service import build
from tests.conftest import free_port


@pytest.fixture
def make_bridge():
    nodes = []

    def make(**params):
        node = build(ZenohSettings(connect=[], listen=[f"tcp/127.0.0.1:{free_port()}"]), SimParams(**params))
        nodes.append(node)
        return node, node.shell

    yield make
    for node in nodes:
        node.close()


def drive(bridge, source: str, speed: float, seconds: float) -> list[float]:
    """Tick the real-time clock for ``seconds`` of sim time under one command; the sim times seen."""
    times = []
    for _ in range(round(seconds * 40)):
        bridge.command = DriveCommand(stamp=bridge.sim.time, source=source, speed=speed, steering_angle=0.0)
        bridge.command_at = time.monotonic()
        bridge.tick()
        times.append(bridge.sim.time)
    return times


def test_a_car_held_by_safety_restarts_after_auto_reset_seconds(make_bridge):
    node, bridge = make_bridge(auto_reset=0.5)
    start = (bridge.sim.state.x, bridge.sim.state.y)
    drive(bridge, "autonomy", 1.0, 1.0)
    assert abs(bridge.sim.state.x - start[0]) + abs(bridge.sim.state.y - start[1]) > 0.5
    v0, p = bridge.sim.state.speed, bridge.node.params
    times = drive(bridge, "safety", 0.0, 1.2)
    restarted = [i for i in range(1, len(times)) if times[i] < times[i - 1]]
    assert len(restarted) == 1, times
    # The hold counts from standstill: latency, then braking from v0, then 0.5 s held, then a new run.
    held_from = p.command_latency + v0 / p.max_decel
    assert 0.5 <= times[restarted[0] - 1] - 1.0 - held_from <= 0.5 + 2 / 40
    assert abs(bridge.sim.state.x - start[0]) < 0.05 and abs(bridge.sim.state.y - start[1]) < 0.05


def test_no_restart_without_auto_reset_nor_under_a_persons_estop(make_bridge):
    _, off = make_bridge(auto_reset=0.0)
    drive(off, "autonomy", 1.0, 0.5)
    times = drive(off, "safety", 0.0, 2.0)
    assert times == sorted(times)
    _, estop = make_bridge(auto_reset=0.5)
    drive(estop, "autonomy", 1.0, 0.5)
    times = drive(estop, "dashboard", 0.0, 2.0)  # the dashboard's E-STOP
    assert times == sorted(times)


def test_the_end_of_a_run_restarts_it_with_auto_reset(make_bridge):
    _, bridge = make_bridge(auto_reset=0.5, end=EndCondition(time_limit=1.0))
    times = drive(bridge, "autonomy", 1.0, 2.0)
    assert any(b < a for a, b in zip(times, times[1:])), "the ended run was never restarted"
    assert not bridge.sim.finished


def test_the_reset_counter_restarts_the_run_and_keeps_the_start_pose(make_bridge):
    node, bridge = make_bridge()
    start = (bridge.sim.state.x, bridge.sim.state.y)
    drive(bridge, "autonomy", 1.0, 1.0)
    seq = bridge.sim.seq
    node.set_params({"reset": 1})
    assert bridge.sim.time == 0.0 and (bridge.sim.state.x, bridge.sim.state.y) == start
    assert bridge.sim.seq == seq  # scan numbers keep counting up
    assert node.params.start_x == SimParams().start_x
