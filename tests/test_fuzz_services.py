"""Bad input over the wire: every subscriber of every control-path service gets garbage, and the
parameter interface gets absurd values. Nothing crashes, each rejection is counted in health, the
loop keeps driving on the good data, and refused parameter changes answer with a reason."""

from __future__ import annotations

import math
import struct
import time

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from schemas import DriveCommand, LaserScan, encode
from schemas.codec import SCHEMA_VERSION
from schemas.topics import DRIVE_AUTONOMY, DRIVE_OUT, DRIVE_SAFETY, DRIVE_TELEOP, SCAN, TRUTH, WALLS
from schemas.services import ANSWERING
from tests.conftest import CONTROL_PATH, wait_for

SUBSCRIBED = {SCAN: ["perception", "safety"], WALLS: ["controller"], DRIVE_AUTONOMY: ["mux"], DRIVE_SAFETY: ["mux"],
              DRIVE_TELEOP: ["mux"], DRIVE_OUT: ["safety", "sim_bridge"]}


def _valid_scan() -> bytes:
    return encode(LaserScan(stamp=1.0, angle_min=-2.35, angle_max=2.35, angle_increment=4.7 / 1080, range_min=0.06,
                            range_max=10.0, ranges=np.ones(1081, dtype=np.float32)))


def _corruptions(valid: bytes):
    """Deterministic families of bad payloads built from a valid one."""
    yield b""
    yield valid[:3]
    yield b"XX" + valid[2:]
    yield valid[:2] + bytes([SCHEMA_VERSION + 7]) + valid[3:]
    yield valid[:-4]
    yield valid + b"\0" * 4096
    nan_stamp = bytearray(valid)
    struct.pack_into("<d", nan_stamp, 4, math.nan)
    yield bytes(nan_stamp)
    yield valid[:4] + b"\xff" * 64  # absurd counts and values


bad_payloads = st.one_of(st.binary(max_size=2000), st.sampled_from(list(_corruptions(_valid_scan()))),
                         st.sampled_from(list(_corruptions(encode(DriveCommand(stamp=1.0, speed=1.0))))))


def test_garbage_on_every_subscriber_is_rejected_counted_and_survived(stack_factory):
    stack = stack_factory()
    client = stack.client
    drive = client.tap(DRIVE_OUT)
    assert wait_for(lambda: drive.latest is not None and drive.latest.speed > 0.5, timeout=30), "car never drove"
    publishers = {topic: client.publisher_raw(topic) for topic in SUBSCRIBED}
    tried = {"n": 0}

    @settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(st.sampled_from(list(SUBSCRIBED)), bad_payloads)
    def send(topic, payload):
        publishers[topic](payload)
        tried["n"] += 1
        time.sleep(0.002)

    send()
    print(f"fuzz: {tried['n']} bad payloads published")
    time.sleep(1.5)
    health = client.health(wait=1.5)
    for name in CONTROL_PATH:
        assert name in health, f"{name} published no health after the fuzzing (crashed?)"
    subscribers = {s for names in SUBSCRIBED.values() for s in names}
    for name in subscribers:
        assert health[name].rejected > 0, f"{name} counted no rejection"
        assert health[name].last_error, f"{name} recorded no reason"
    assert sorted(client.alive()) == sorted(CONTROL_PATH)
    assert all(stack.launcher.pid(n) is not None for n in CONTROL_PATH)
    restarts = {m.name: m.restarts for m in stack.launcher.managed}
    assert not any(restarts.values()), f"services restarted during fuzzing: {restarts}"
    # The loop still runs on the good data.
    mark = time.monotonic()
    assert wait_for(lambda: any(t > mark and m.source == "autonomy" and m.speed > 0.5 for t, m in list(drive.samples)), timeout=5)
    truth = client.tap(TRUTH)
    assert wait_for(lambda: truth.latest is not None, timeout=5) and not truth.latest.collision


def test_absurd_parameter_changes_are_refused_with_reasons(stack_factory):
    stack = stack_factory(names=list(ANSWERING))
    client = stack.client
    before = {n: client.get_params(n).values for n in ANSWERING}
    values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**12, max_value=10**12),
                       st.text(max_size=8), st.none(), st.lists(st.integers(), max_size=3))
    tried = {"n": 0, "refused": 0}

    @settings(max_examples=120, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(st.sampled_from(list(before)), st.data())
    def change(service, data):
        keys = list(before[service]) + ["not_a_parameter"]
        key = data.draw(st.sampled_from(keys))
        value = data.draw(values)
        reply = client.set_params(service, {key: value})
        tried["n"] += 1
        if not reply.ok:
            tried["refused"] += 1
            assert reply.reason, "a refusal must say why"
        else:
            # Accepted only if it validates; restore the last good values for the next draw.
            restore = client.set_params(service, before[service])
            assert restore.ok, restore.reason

    change()
    print(f"params fuzz: {tried['n']} changes tried, {tried['refused']} refused")
    assert tried["refused"] > 0
    for name, values in before.items():
        assert client.get_params(name).values == values, f"{name} lost its last good parameters"
    # Non-JSON payloads are refused too.
    raw = client.session.get(f"wf/{client.car}/params/controller", payload=b"{not json", timeout=2.0)
    replies = list(raw)
    assert replies and replies[0].err is not None and b"not JSON" in replies[0].err.payload.to_bytes()
