"""The rate limit and outbox of a service's network log (services/runtime/logsend.py), and that
Node.log sends its lines on log/<service> (the token line of the dashboard never)."""

from __future__ import annotations

import threading
import time

import zenoh

from schemas.codec import decode, encode
from schemas.messages import LogLine
from services.runtime.logsend import OUTBOX_LINES, LogSender


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_burst_then_the_rate_and_the_suppressed_count():
    clock = Clock()
    s = LogSender(rate=10.0, burst=5, clock=clock)
    sent = [s.offer(f"line {i}") for i in range(8)]
    assert sent == [True] * 5 + [False] * 3
    out = s.drain()
    assert [p.text for p in out] == [f"line {i}" for i in range(5)] and all(p.suppressed == 0 for p in out)
    assert [p.seq for p in out] == [1, 2, 3, 4, 5]
    clock.t = 0.25  # 2.5 tokens
    assert [s.offer("a"), s.offer("b"), s.offer("c")] == [True, True, False]
    a, b = s.drain()
    assert a.suppressed == 3 and b.suppressed == 0  # the first line after a gap says how many were kept off
    assert a.seq == 9 and s.suppressed_total == 4


def test_a_flood_is_bounded_by_the_rate():
    clock = Clock()
    s = LogSender(rate=20.0, burst=50, clock=clock)
    sent = 0
    for i in range(10_000):  # 10,000 lines in 10 s
        clock.t = i * 1e-3
        sent += s.offer("x")
    assert 50 + 20 * 10 - 2 <= sent <= 50 + 20 * 10 + 1
    assert len(s.drain()) <= OUTBOX_LINES


def test_an_undrained_outbox_keeps_the_newest_and_counts_the_rest():
    clock = Clock()
    s = LogSender(rate=1e9, burst=10**6, clock=clock)
    for i in range(OUTBOX_LINES + 30):
        s.offer(f"{i}")
    out = s.drain()
    assert len(out) == OUTBOX_LINES and out[-1].text == str(OUTBOX_LINES + 29)
    assert out[0].suppressed == 0 and sum(p.suppressed for p in out) == 30


def test_a_log_line_round_trips_the_codec():
    line = LogLine(service="mux", wall_time=1.5, seq=3, level="warning", text="ä line", suppressed=2)
    assert decode(encode(line), LogLine) == line


def test_node_log_goes_on_the_log_topic_and_publish_false_stays_local(capsys):
    from schemas.topics import log_key
    from services.runtime.node import Node
    from services.runtime.zenoh_config import ZenohSettings, open_session

    session = open_session(ZenohSettings(connect=[], listen=[]))
    got: list[LogLine] = []
    sub = session.declare_subscriber(log_key("car0", "*"), lambda s: got.append(decode(s.payload.to_bytes(), LogLine)))
    node = Node("probe", ZenohSettings(connect=[], listen=[]), session=session)
    capsys.readouterr()
    try:
        node.log("hello there")
        node.log("secret 1234", publish=False)
        node.error("it broke")
        deadline = time.monotonic() + 3
        while len(got) < 2 and time.monotonic() < deadline:
            node.spin_once(0.05)
        time.sleep(0.1)
        assert [(m.service, m.level, m.text) for m in got] == [("probe", "info", "hello there"), ("probe", "error", "it broke")]
        assert "secret 1234" in capsys.readouterr().out  # the log file still has it
    finally:
        node.close()
        sub.undeclare()
        session.close()


def test_a_late_reader_gets_the_recent_lines_by_query():
    from schemas.topics import LOG_HISTORY, log_key
    from services.runtime.node import Node
    from services.runtime.zenoh_config import ZenohSettings, open_session

    session = open_session(ZenohSettings(connect=[], listen=[]))
    node = Node("probe", ZenohSettings(connect=[], listen=[]), session=session)
    try:
        for i in range(LOG_HISTORY + 5):
            node.log(f"early {i}")
            if i % 40 == 0:
                node._send_log()  # the rate limit's burst would keep some off otherwise
                node._log_sender._tokens = 1e9
        node._send_log()
        got: list[LogLine] = []
        done = threading.Event()

        def ask() -> None:
            for reply in session.get(log_key("car0", "*"), timeout=3.0, consolidation=zenoh.ConsolidationMode.NONE):
                if reply.ok is not None:
                    got.append(decode(reply.ok.payload.to_bytes(), LogLine))
            done.set()

        threading.Thread(target=ask, daemon=True).start()
        deadline = time.monotonic() + 5
        while not done.is_set() and time.monotonic() < deadline:
            node.spin_once(0.05)  # the service thread answers
        assert done.is_set()
        texts = [m.text for m in got if m.service == "probe"]
        assert texts == [f"early {i}" for i in range(5, LOG_HISTORY + 5)], texts[:3]
    finally:
        node.close()
        session.close()
