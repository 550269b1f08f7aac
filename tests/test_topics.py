"""The topic table's staleness rule: a topic is stale when its newest sample is older than
stale_periods / rate_hz (10 periods, openpilot's SubMaster rule; 3 beats for the 1 Hz health)."""

from __future__ import annotations

import math

import pytest

from schemas.messages import ParamReply
from schemas.topics import DRIVE_ESTOP, DRIVE_OUT, SCAN, TOPICS, Topic, health_topic


@pytest.mark.parametrize("topic, after", [(SCAN, 0.25), (DRIVE_OUT, 0.2), (DRIVE_ESTOP, 1.0), (health_topic("mux"), 3.0)],
                         ids=lambda x: getattr(x, "name", x))
def test_stale_after_is_periods_over_rate(topic, after):
    assert topic.stale_after == pytest.approx(after)


def test_a_40_hz_scan_is_fresh_at_a_quarter_second_and_stale_just_after():
    assert not SCAN.is_stale(0.0)
    assert not SCAN.is_stale(0.1)  # four scans missed: jitter, not a dead sensor
    assert not SCAN.is_stale(0.25)  # the bound itself is still fresh
    assert SCAN.is_stale(0.2501)
    assert SCAN.is_stale(5.0)


def test_no_sample_yet_is_stale():
    assert SCAN.is_stale(None)
    assert health_topic("mux").is_stale(None)


def test_health_is_stale_after_three_missed_beats():
    beat = health_topic("perception")
    assert not beat.is_stale(2.9) and not beat.is_stale(3.0)
    assert beat.is_stale(3.01)


def test_a_topic_without_a_rate_never_goes_stale_by_age():
    on_change = Topic("params_state/sim_bridge", ParamReply, 0.0, "queue")
    assert on_change.stale_after == math.inf
    assert not on_change.is_stale(1e9)
    assert on_change.is_stale(None)


def test_every_declared_topic_has_a_finite_positive_bound():
    for topic in TOPICS:
        assert 0 < topic.stale_after < 2.0, topic.name  # every data topic runs at >= 10 Hz
