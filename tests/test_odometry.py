"""The odom topic (nav_msgs/Odometry in 2D) from the simulator: wheel odometry that equals the
truth without noise and drifts as a real car's does with it, on its own random stream so nothing
else about a run changes; and the sim bridge publishes it with every scan. (The car bridge's
odometry is tested in tests/test_car_bridge.py against hand-written CDR.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.params import SimParams
from schemas.topics import ODOM
from sim_bridge.simulator import make_simulator
from tests.conftest import wait_for

START = {"map": "building_31"}


def _drive(odom_noise: bool, steps: int = 400):
    sim = make_simulator(SimParams(**START))
    sim.odom_noise = odom_noise
    sim.reset(sim.start)
    scans = []
    for i in range(steps):
        sim.advance(1.5, -0.1 * math.sin(i / 60.0), 0.025)  # along building 31's south wall, weaving
        if i % 50 == 0:
            scans.append(sim.scan().ranges.copy())
    return sim, scans


def _in_start_frame(sim) -> tuple[float, float, float]:
    s, p = sim.state, sim.start
    c, sn = math.cos(p.yaw), math.sin(p.yaw)
    dx, dy = s.x - p.x, s.y - p.y
    return c * dx + sn * dy, -sn * dx + c * dy, math.remainder(s.yaw - p.yaw, 2 * math.pi)


def test_noiseless_odometry_is_the_truth_in_the_start_frame():
    sim, _ = _drive(odom_noise=False)
    assert not sim.collided and sim.travelled > 10.0
    odom = sim.odometry()
    truth = _in_start_frame(sim)
    assert np.allclose((odom.x, odom.y, odom.yaw), truth, atol=1e-6), ((odom.x, odom.y, odom.yaw), truth)
    assert odom.speed == sim.state.speed and (odom.frame_id, odom.child_frame_id, odom.source) == ("odom", "base_link", "sim")


def test_noisy_odometry_drifts_like_wheels_and_changes_nothing_else():
    clean, clean_scans = _drive(odom_noise=False)
    noisy, noisy_scans = _drive(odom_noise=True)
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(clean_scans, noisy_scans))  # the LiDAR's stream is untouched
    assert (noisy.state.x, noisy.state.y) == (clean.state.x, clean.state.y)
    o, truth = noisy.odometry(), _in_start_frame(noisy)
    error = math.hypot(o.x - truth[0], o.y - truth[1])
    assert 1e-3 * noisy.travelled < error < 0.1 * noisy.travelled, (error, noisy.travelled)
    again, _ = _drive(odom_noise=True)
    assert (again.odometry().x, again.odometry().y) == (o.x, o.y)  # seeded: the same drift every run


def test_the_sim_bridge_publishes_odometry_with_every_scan(stack_factory):
    stack = stack_factory(names=["sim_bridge"])
    tap = stack.client.tap(ODOM)
    assert wait_for(lambda: len(tap.messages()) >= 40, timeout=20), "no odometry from the sim bridge"
    got = tap.messages()
    assert all(m.source == "sim" and m.frame_id == "odom" for m in got)
    stamps = [m.stamp for m in got]
    assert stamps == sorted(stamps) and np.median(np.diff(stamps)) == pytest.approx(0.025)  # one per 40 Hz scan, on the scans' clock
