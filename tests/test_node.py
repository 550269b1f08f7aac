"""Node's public surface beyond subscribe/publish: an injected session (two Nodes, one in-process
zenoh session, no port), ``latest`` / ``age`` / ``stale`` of a subscribed topic, raw subscriptions
the Node owns, and the hooks a service shell uses instead of patching the Node (``health_extra``,
``on_close``, ``error``, ``replace_handler``)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from schemas.messages import DriveCommand, LaserScan
from schemas.topics import DRIVE_OUT, SCAN, WALLS, Topic, alive_key
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings, listening_endpoints, open_session
from tests.conftest import wait_for

PORTLESS = ZenohSettings(connect=[], listen=[])
"""Neither connects nor listens: all traffic stays inside the one session."""


@pytest.fixture
def session():
    s = open_session(PORTLESS)
    yield s
    s.close()


def cmd(seq: int) -> DriveCommand:
    return DriveCommand(stamp=float(seq), seq=seq, source="autonomy", speed=1.0, steering_angle=0.0)


def spin_until(node: Node, predicate, timeout: float = 5.0):
    return wait_for(lambda: node.spin_once(0.02) or predicate(), timeout=timeout, interval=0.0)


def test_two_nodes_on_one_session_talk_without_a_port(session) -> None:
    before = set(listening_endpoints())
    talker = Node("n_talker", PORTLESS, session=session)
    listener = Node("n_listener", PORTLESS, session=session)
    try:
        assert talker.session is session and listener.session is session
        seen: list[int] = []
        listener.subscribe(DRIVE_OUT, lambda m: seen.append(m.seq), latest=False)
        out = talker.publisher(DRIVE_OUT)
        for seq in range(1, 4):
            out.put(cmd(seq))
        assert spin_until(listener, lambda: seen == [1, 2, 3]), seen  # zenoh delivers to local subscribers
        assert set(listening_endpoints()) == before  # and no socket was opened for it
    finally:
        listener.close()
        talker.close()


def test_closing_a_node_leaves_a_given_session_open(session) -> None:
    first = Node("n_first", PORTLESS, session=session)
    got: list[int] = []
    first.subscribe(DRIVE_OUT, lambda m: got.append(m.seq), latest=False)
    first.close()
    second = Node("n_second", PORTLESS, session=session)  # the session still works for others
    seen: list[int] = []
    try:
        second.subscribe(DRIVE_OUT, lambda m: seen.append(m.seq), latest=False)
        second.publisher(DRIVE_OUT).put(cmd(7))
        assert spin_until(second, lambda: seen == [7])
        first.spin_once(0.05)
        assert got == []  # the closed node's subscriber was undeclared
    finally:
        second.close()


def test_latest_is_the_newest_decoded_sample_and_garbage_does_not_replace_it(session) -> None:
    node = Node("n_latest", PORTLESS, session=session)
    try:
        node.subscribe(DRIVE_OUT, lambda m: None, latest=False)
        assert node.latest(DRIVE_OUT) is None
        out = node.publisher(DRIVE_OUT)
        for seq in (1, 2, 3):
            out.put(cmd(seq))
        assert spin_until(node, lambda: node.latest(DRIVE_OUT) is not None and node.latest(DRIVE_OUT).seq == 3)
        session.put(DRIVE_OUT.key(node.car), b"garbage")
        assert spin_until(node, lambda: node.health().rejected == 1)
        assert node.latest(DRIVE_OUT) == cmd(3)
    finally:
        node.close()


def test_age_counts_from_arrival_on_the_monotonic_clock(session) -> None:
    node = Node("n_age", PORTLESS, session=session)
    try:
        node.subscribe(DRIVE_OUT, lambda m: None)
        assert node.age(DRIVE_OUT) is None
        before = time.monotonic()
        node.publisher(DRIVE_OUT).put(cmd(1))
        assert spin_until(node, lambda: node.age(DRIVE_OUT) is not None)
        first = node.age(DRIVE_OUT)
        assert 0.0 <= first <= time.monotonic() - before
        time.sleep(0.2)
        assert node.age(DRIVE_OUT) >= first + 0.2
    finally:
        node.close()


def test_stale_follows_the_topics_rate(session) -> None:
    fast = Topic("test/fast", DriveCommand, 100.0)  # stale 10 periods = 0.1 s after its last sample
    node = Node("n_stale", PORTLESS, session=session)
    try:
        node.subscribe(fast, lambda m: None)
        assert node.stale(fast)  # nothing yet
        node.publisher(fast).put(cmd(1))
        assert spin_until(node, lambda: node.latest(fast) is not None)
        assert not node.stale(fast) or node.age(fast) > 0.1  # fresh unless this machine paused us
        time.sleep(0.15)
        assert node.stale(fast) and node.age(fast) > fast.stale_after
    finally:
        node.close()


def test_latest_and_age_refuse_a_topic_not_subscribed(session) -> None:
    node = Node("n_unsub", PORTLESS, session=session)
    try:
        for ask in (node.latest, node.age, node.stale):
            with pytest.raises(ValueError, match="does not subscribe to scan"):
                ask(SCAN)
    finally:
        node.close()


def test_subscribe_raw_gets_data_and_liveliness_and_is_undeclared_at_close(session) -> None:
    node = Node("n_raw", PORTLESS, session=session)
    keys: list[str] = []
    tokens: list[str] = []
    closed = False
    try:
        node.subscribe_raw(f"wf/{node.car}/raw/**", lambda s: keys.append(str(s.key_expr)))
        node.subscribe_raw(alive_key(node.car, "*"), lambda s: tokens.append(str(s.key_expr)), liveliness=True, history=True)
        session.put(f"wf/{node.car}/raw/a", b"1")
        assert wait_for(lambda: keys == [f"wf/{node.car}/raw/a"], timeout=5)
        assert wait_for(lambda: alive_key(node.car, "n_raw") in tokens, timeout=5)  # its own token, from history
        with pytest.raises(ValueError, match="liveliness"):
            node.subscribe_raw("wf/x", lambda s: None, history=True)
        node.close()
        closed = True
        session.put(f"wf/{node.car}/raw/b", b"2")
        time.sleep(0.2)
        assert keys == [f"wf/{node.car}/raw/a"]
    finally:
        if not closed:
            node.close()


def test_a_service_runs_on_an_injected_session(session) -> None:
    """The perception service and a probe Node share one session: scans in, walls out, no port."""
    from services.perception.service import build

    perception = build(PORTLESS, session=session)
    probe = Node("n_probe", PORTLESS, session=session)
    try:
        probe.subscribe(WALLS, lambda w: None)
        scans = probe.publisher(SCAN)
        n = 1081
        ranges = np.full(n, 2.0, dtype=np.float32)
        seq = [0]

        def step() -> bool:
            seq[0] += 1
            scans.put(LaserScan(stamp=seq[0] * 0.025, seq=seq[0], angle_min=-2.356194, angle_max=2.356194,
                                angle_increment=4.712389 / (n - 1), range_min=0.06, range_max=10.0, ranges=ranges))
            perception.spin_once(0.05)
            probe.spin_once(0.05)
            return probe.latest(WALLS) is not None

        assert wait_for(step, timeout=10, interval=0.0), "no walls came back"
        walls = probe.latest(WALLS)
        assert 1 <= walls.seq <= seq[0] and walls.method == perception.params.method
        assert not probe.stale(WALLS) or probe.age(WALLS) > WALLS.stale_after
    finally:
        probe.close()
        perception.close()


def test_health_extra_adds_a_services_own_fields(session) -> None:
    node = Node("n_health", PORTLESS, session=session)
    try:
        assert node.health().clamped == 0 and node.health().governed == 0
        counts = {"clamped": 3, "governed": 5}
        node.health_extra = lambda: dict(counts)
        counts["clamped"] = 4  # read at each health(), not when the hook was set
        health = node.health()
        assert (health.clamped, health.governed, health.service) == (4, 5, "n_health")
    finally:
        node.close()


def test_error_sets_last_error_without_counting_a_rejection(session) -> None:
    node = Node("n_error", PORTLESS, session=session)
    try:
        node.error("state file not written")
        assert node.health().last_error == "state file not written" and node.health().rejected == 0
    finally:
        node.close()


def test_on_close_runs_first_while_the_session_is_open(session) -> None:
    node = Node("n_close", PORTLESS, session=session)
    seen: list[bool] = []
    node.on_close = lambda: seen.append(node.stop_event.is_set())
    node.close()
    assert seen == [False]  # before the Node stopped and undeclared anything


def test_replace_handler_taps_a_subscription(session) -> None:
    node = Node("n_tap", PORTLESS, session=session)
    own: list[int] = []
    tapped: list[int] = []
    try:
        node.subscribe(DRIVE_OUT, lambda m: own.append(m.seq), latest=False)
        handle = node.replace_handler(DRIVE_OUT, lambda m: (tapped.append(m.seq), handle(m)))
        node.publisher(DRIVE_OUT).put(cmd(1))
        assert spin_until(node, lambda: own == [1])
        assert tapped == [1]
        with pytest.raises(ValueError, match="does not subscribe to scan"):
            node.replace_handler(SCAN, lambda m: None)
    finally:
        node.close()


def _alive(session, car: str, name: str) -> bool:
    return any(True for _ in session.liveliness().get(alive_key(car, name), timeout=1.0))


def test_a_node_made_with_announce_false_is_alive_only_once_it_announces(session) -> None:
    """An observer is not "alive" while its web server is still to start: the token waits for
    ``announce()`` (Observer.run), so whoever waits for alive/dashboard finds the page answering."""
    node = Node("n_later", PORTLESS, session=session, announce=False)
    try:
        assert not _alive(session, node.car, "n_later")
        node.announce()
        node.announce()  # a second call declares nothing more
        assert wait_for(lambda: _alive(session, node.car, "n_later"), timeout=5.0)
    finally:
        node.close()
    assert wait_for(lambda: not _alive(session, node.car, "n_later"), timeout=5.0)


def test_an_observer_announces_when_it_serves_not_when_it_is_made(session, monkeypatch) -> None:
    from services.runtime import observer

    made: list[Node] = []
    real_node = observer.Node

    def node_on_session(name, settings, params, announce=True):
        made.append(real_node(name, settings, params, session=session, announce=announce))
        return made[-1]

    monkeypatch.setattr(observer, "Node", node_on_session)
    monkeypatch.setattr(observer.os, "nice", lambda n: 0)
    obs = observer.Observer("n_observer", PORTLESS, None)
    assert not _alive(session, obs.car, "n_observer")
    obs.stop_event.set()  # run() serves until the stop event: announce, then close at once
    seen = []
    obs.node.announce, real_announce = (lambda: (seen.append(True), real_announce())), obs.node.announce
    obs.run()
    assert seen == [True]


def test_another_cars_keys_and_unsubscribe_stop_delivery_and_drop_what_is_pending(session) -> None:
    """An observer watching another car: ``subscribe(car=...)`` and ``publisher(car=...)`` use
    that car's keys; ``unsubscribe`` ends delivery, and a sample already queued but not yet
    handled is dropped with the inbox (a switched page never sees the old car again)."""
    node = Node("n_watch", PORTLESS, session=session)
    other = Node("n_other", ZenohSettings(connect=[], listen=[], car="car1"), session=session)
    got: list[int] = []
    try:
        sub = node.subscribe(DRIVE_OUT, lambda m: got.append(m.seq), car="car1")
        mine = node.publisher(DRIVE_OUT)  # node's own car: not car1's topic
        theirs = other.publisher(DRIVE_OUT)
        to_car1 = node.publisher(DRIVE_OUT, car="car1")
        mine.put(cmd(1))
        theirs.put(cmd(2))
        assert spin_until(node, lambda: got == [2]), got  # drive/out keeps the newest: one at a time
        to_car1.put(cmd(3))
        assert spin_until(node, lambda: got == [2, 3]), got
        theirs.put(cmd(4))
        time.sleep(0.2)  # queued in the inbox, not yet handled
        node.unsubscribe(sub)
        theirs.put(cmd(5))
        node.spin_once(0.2)
        assert got == [2, 3]
        to_car1.close()
        to_car1.close()  # twice is harmless
    finally:
        other.close()
        node.close()


def test_own_listening_endpoints_asked_of_the_sockets_equal_the_proc_table() -> None:
    """Health's ``listening`` comes from the process's own sockets (cheap); /proc/net/tcp says the same."""
    import socket

    from services.runtime.zenoh_config import _table_listeners

    socks = []
    try:
        for family, host in ((socket.AF_INET, "127.0.0.1"), (socket.AF_INET, "0.0.0.0"), (socket.AF_INET6, "::1")):
            s = socket.socket(family, socket.SOCK_STREAM)
            socks.append(s)
            s.bind((host, 0))
            s.listen()
        unlistened = socket.socket()
        socks.append(unlistened)
        unlistened.bind(("127.0.0.1", 0))  # bound, not listening: not an endpoint
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        socks.append(udp)
        udp.bind(("127.0.0.1", 0))
        own = listening_endpoints()
        assert own == _table_listeners("self")
        for s in socks[:3]:
            host, port = s.getsockname()[:2]
            assert f"tcp/{f'[{host}]' if s.family == socket.AF_INET6 else host}:{port}" in own
        assert not any(e.endswith(f":{unlistened.getsockname()[1]}") for e in own)
    finally:
        for s in socks:
            s.close()
