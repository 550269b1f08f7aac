"""The one small base every service uses: typed pub/sub, latest-wins inboxes, live parameters,
liveliness and health, timers, and clean shutdown.

Zenoh callbacks only store the raw payload and wake the service's own thread; decoding, the
service's handlers, parameter changes and every zenoh call happen on that thread, so no zenoh call
is ever made from inside a zenoh callback, and a slow handler skips stale samples of state topics
instead of queueing them.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Generic, TypeVar

import numpy as np
import zenoh
from pydantic import BaseModel

from schemas.codec import DecodeError, decode, encode
from schemas.messages import LogLine, ParamReply, ServiceHealth
from schemas.params import ParamError, Params
from schemas.topics import (
    LOG_BURST, LOG_HISTORY, LOG_RATE_HZ, Topic, alive_key, health_topic, log_key, log_topic, params_key, params_state_key,
)
from services.runtime import supervision
from services.runtime.logsend import LogSender
from services.runtime.zenoh_config import ZenohSettings, listening_endpoints, open_session

M = TypeVar("M", bound=BaseModel)
P = TypeVar("P", bound=Params)


@dataclass
class _Inbox:
    topic: Topic
    handler: Callable[[Any], None]
    latest: bool
    pending: collections.deque = field(default_factory=collections.deque)
    decoder: Callable[[bytes], Any] | None = None


@dataclass
class _Timer:
    period: float
    fn: Callable[[], None]
    due: float


class Publisher(Generic[M]):
    """Typed publisher: encodes with the wire codec (made by :meth:`Node.publisher`)."""

    def __init__(self, node: "Node", topic: Topic, mute_at: float | None = None, car: str | None = None) -> None:
        self.topic = topic
        self._pub = node.session.declare_publisher(
            topic.key(car or node.car), congestion_control=zenoh.CongestionControl.DROP, express=True
        )
        self._mute_at = node._mute_at if mute_at is None else mute_at
        self._counts = node._output_counts if mute_at is None else None  # health counts what went out (not itself)

    def put(self, message: M) -> None:
        """Send one message (dropped, not queued, when the network is congested).

        Args:
            message: A message of this topic's type.
        """
        if self._mute_at != float("inf") and time.monotonic() >= self._mute_at:
            return  # fault injection (WF_FAULT_MUTE_<NAME>): alive, healthy, and silent
        self._pub.put(encode(message))
        if self._counts is not None:
            self._counts[self.topic.name] = self._counts.get(self.topic.name, 0) + 1

    @property
    def matched(self) -> bool:
        """Some subscriber is known to this session for the topic: a put now reaches it."""
        try:
            return bool(self._pub.matching_status.matching)
        except Exception:
            return False  # undeclared, or the session is gone

    def close(self) -> None:
        """Undeclare it (a publisher for another car that is no longer watched)."""
        try:
            self._pub.undeclare()
        except Exception:
            pass  # undeclared already, or the session is gone


class SharedSession:
    """One zenoh session for every Node of a composed process (``wallfollow up --compose``, shared
    mode): messages between its nodes are delivered inside the process, not over a socket. Each
    node acquires it; the last release closes it."""

    def __init__(self, settings: ZenohSettings) -> None:
        self.settings = settings
        self.session: zenoh.Session | None = None
        self.users = 0
        self.lock = threading.Lock()

    def acquire(self, stop: threading.Event, log: Callable[[str], None]) -> zenoh.Session:
        with self.lock:
            if self.session is None:
                self.session = open_session(self.settings, stop, log=log)
            self.users += 1
            return self.session

    def release(self) -> None:
        with self.lock:
            self.users -= 1
            if self.users == 0 and self.session is not None:
                self.session.close()
                self.session = None


shared_session: SharedSession | None = None
"""Set by services.runtime.compose before it builds the nodes of a composed process that share
one session; None (the default) gives every Node its own session."""

shared_wake: threading.Condition | None = None
"""Set by services.runtime.compose before it builds nodes that one thread serves (``WF_COMPOSE_THREADS=one``):
their callbacks all wake that thread; None (the default) gives every Node its own."""


class Node(Generic[P]):
    """One service: its zenoh session, inputs, outputs, timers, parameters, liveliness and health.

    Args:
        name: The service's name (its keys ``alive/<name>``, ``health/<name>``, ``params/<name>``).
        settings: How to reach the network, and the car (``settings.car``) the keys live under.
        params: The service's live parameters (overridden by ``WF_PARAMS``), None for a service
            without any (no ``params/<name>`` queryable then).
        session: A zenoh session to use instead of opening one; the Node does not own it: ``close``
            undeclares what the Node declared and leaves the session open. Several Nodes may share
            one, e.g. in a test, where samples between them are delivered in the process, no port
            needed (``ZenohSettings(connect=[], listen=[])`` opens none).
        announce: Declare the liveliness token ``alive/<name>`` now. False for a service that is
            not ready to serve once its Node exists (an observer whose web server is still to
            start): it calls :meth:`announce` when it is, so "alive" always means "answering".
    """

    def __init__(self, name: str, settings: ZenohSettings, params: P | None = None,
                 session: zenoh.Session | None = None, announce: bool = True) -> None:
        self.name = name
        self.car = settings.car
        self._log_sender = LogSender(LOG_RATE_HZ, LOG_BURST)
        """Lines printed with :meth:`log`, waiting for the service thread to send them on
        ``log/<name>`` (rate-limited: services/runtime/logsend.py)."""
        self._log_pub: Publisher | None = None
        self._log_history: collections.deque[LogLine] = collections.deque(maxlen=LOG_HISTORY)
        """The last lines sent, for a reader that starts later (a query on ``log/<name>``)."""
        self._log_queries: collections.deque = collections.deque(maxlen=64)
        self.settings = settings
        if params is not None:
            overrides = json.loads(os.environ.get("WF_PARAMS") or "{}").get(name)
            if overrides:
                params = params.merged(overrides)  # a bad override fails loudly at start
        self.params: P | None = params
        self.on_params: Callable[[P, P], None] | None = None
        """Called on the service thread with (old, new) when a change validates, before it takes
        effect; raising ParamError or ValueError refuses the change with that reason."""
        self.health_extra: Callable[[], dict[str, Any]] | None = None
        """Set by a service whose health has fields of its own (e.g. the mux's ``clamped`` and
        ``governed``): called by :meth:`health`, its dict of ``ServiceHealth`` fields replaces
        those fields of what the Node measured."""
        self.on_close: Callable[[], None] | None = None
        """Called first thing in :meth:`close`, on the closing thread, while the session is still
        open (e.g. the car bridge's last zero-speed command to the car); it may be called twice."""
        self.shell: Any = None
        """The service's shell, the small class holding its state (``SimBridge``, ``MuxShell``,
        ...), set by the service's ``build``: tests and benchmarks look inside through it. None for
        a Node that no service built."""
        self.stop_event = threading.Event()
        self._wake = shared_wake if shared_wake is not None else threading.Condition()
        self._inboxes: list[_Inbox] = []
        self._inbox_of: dict[int, _Inbox] = {}
        """id(zenoh subscriber) -> its inbox (for :meth:`unsubscribe`)."""
        self._timers: list[_Timer] = []
        self._queries: collections.deque = collections.deque(maxlen=256)
        self._started = time.monotonic()
        self._processed = 0
        self._rejected = 0
        self._dropped = 0
        self._last_error = ""
        self._latencies: collections.deque = collections.deque(maxlen=400)
        self._arrivals: collections.deque = collections.deque(maxlen=101)
        self._input_counts: dict[str, int] = {}
        self._output_counts: dict[str, int] = {}
        """Valid inputs handled and outputs sent, per topic path (in health: the stall watch)."""
        self._shared = shared_session if session is None else None
        self._owns_session = session is None and self._shared is None
        if session is not None:
            self.session = session
        elif self._shared is not None:
            self.session = self._shared.acquire(self.stop_event, self.log)
        else:
            self.session = open_session(settings, self.stop_event, log=self.log)
        self._latest: dict[Topic, tuple[Any, float]] = {}
        """Per subscribed topic: (newest decoded message, when it arrived, monotonic s)."""
        self.current_received = 0.0
        """While a handler runs: when its message arrived (monotonic, in the zenoh callback)."""
        self._declared: list[Any] = []
        self._fault_delay = float(os.environ.get(f"WF_FAULT_DELAY_{name.upper()}", "0") or 0)
        """Fault injection for tests and benchmarks: extra seconds spent on every input."""
        mute = os.environ.get(f"WF_FAULT_MUTE_{name.upper()}", "")
        self._mute_at = self._started + float(mute) if mute else float("inf")
        """Fault injection (stall tests): this many seconds after start, every publisher but health
        drops what it is given, as a service whose outputs stopped while it still beats."""
        self._keep_warm = float(os.environ.get("WF_KEEP_WARM_MS", "0") or 0) / 1e3
        """Experiment (issue 19, unmeasured): with WF_KEEP_WARM_MS=N the service thread never sleeps
        longer than N ms between inputs (it polls), so code and scheduler state may stay warm across the
        idle gap between scans, at a CPU cost. Off by default; measure it on a quiet machine."""
        self._trace_dir = os.environ.get("WF_TRACE_DIR") or None
        self.trace: collections.deque | None = collections.deque(maxlen=100_000) if self._trace_dir else None
        """With WF_TRACE_DIR set: (topic, seq, arrived, started, done) in monotonic seconds for every
        handled message, written to <dir>/<name>.json at close (``wallfollow bench latency``'s
        per-hop breakdown; CLOCK_MONOTONIC is shared by the processes of one host)."""
        self._token = None
        if announce:
            self.announce()
        watch = supervision.watch_launcher(self.session, self.stop_event, self.log)  # stop when our launcher is gone
        if watch is not None:
            self._declared.append(watch)
        self._health = Publisher(self, health_topic(name), mute_at=float("inf"))
        self._log_pub = Publisher(self, log_topic(name), mute_at=float("inf"))
        self._declared.append(self.session.declare_queryable(log_key(self.car, name), self._on_log_query))
        self.every(0.1, self._send_log)
        if params is not None:
            self._declared.append(self.session.declare_queryable(params_key(self.car, name), self._on_query))
            self._params_state = self.session.declare_publisher(params_state_key(self.car, name))
        self.every(1.0, self._publish_health)

    # --- declarations ---------------------------------------------------------------------

    def subscribe(self, topic: Topic, handler: Callable[[M], None], latest: bool | None = None,
                  decoder: Callable[[bytes], Any] | None = None, car: str | None = None) -> Any:
        """Call ``handler(message)`` on the service thread for every sample of ``topic``.

        State topics keep only the newest sample (older unprocessed ones count as dropped); event
        topics queue every sample. A payload that does not decode is rejected and counted, and
        the handler never sees it.

        Args:
            topic: The topic (its key under this Node's car).
            handler: Called with the decoded message; an exception it raises rejects that message.
            latest: Keep only the newest sample (True) or queue all (False); default: the topic's
                ``delivery``.
            decoder: Replaces the wire codec (e.g. the JSON of ``params_state``); a payload it
                refuses (ValueError) is rejected like a malformed message.
            car: Another car's key instead of this Node's (an observer watching several cars).

        Returns:
            The zenoh subscriber (give it to :meth:`unsubscribe` to stop).
        """
        inbox = _Inbox(topic, handler, topic.delivery == "latest" if latest is None else latest, decoder=decoder)
        self._inboxes.append(inbox)

        def on_sample(sample: zenoh.Sample) -> None:
            arrived = time.monotonic()
            payload = sample.payload.to_bytes()
            with self._wake:
                if inbox.latest and inbox.pending:
                    inbox.pending.clear()
                    self._dropped += 1
                inbox.pending.append((payload, arrived))
                self._wake.notify()

        sub = self.session.declare_subscriber(topic.key(car or self.car), on_sample)
        self._declared.append(sub)
        self._inbox_of[id(sub)] = inbox
        return sub

    def unsubscribe(self, sub: Any) -> None:
        """Undeclare a subscriber of :meth:`subscribe` or :meth:`subscribe_raw` and drop its
        inbox with anything still pending in it (an observer switching to another car).

        Args:
            sub: What ``subscribe`` or ``subscribe_raw`` returned.
        """
        try:
            sub.undeclare()
        except Exception:
            pass  # undeclared already
        self._declared = [d for d in self._declared if d is not sub]
        inbox = self._inbox_of.pop(id(sub), None)
        if inbox is not None:
            with self._wake:
                self._inboxes = [i for i in self._inboxes if i is not inbox]

    def subscribe_raw(self, key: str, callback: Callable[[zenoh.Sample], None], *, liveliness: bool = False,
                      history: bool = False) -> Any:
        """Declare a plain zenoh subscriber that this Node owns (undeclared at :meth:`close`).

        ``callback`` runs on zenoh's thread, not the service thread: it should store what it needs
        and return, and make no zenoh call.

        Args:
            key: A full key expression (e.g. ``alive_key(node.car, "*")``), not a Topic.
            callback: Called with each ``zenoh.Sample``.
            liveliness: Subscribe to liveliness tokens under ``key`` instead of data.
            history: With ``liveliness``, also deliver the tokens alive now.

        Returns:
            The zenoh subscriber.
        """
        if liveliness:
            sub = self.session.liveliness().declare_subscriber(key, callback, history=history)
        elif history:
            raise ValueError("history applies to liveliness subscriptions only")
        else:
            sub = self.session.declare_subscriber(key, callback)
        self._declared.append(sub)
        return sub

    def latest(self, topic: Topic) -> Any | None:
        """The newest sample of a subscribed topic that decoded (what its handler was given).

        Args:
            topic: A topic this Node subscribed to.

        Returns:
            The message, or None when none arrived yet.
        """
        entry = self._latest.get(self._subscribed(topic))
        return None if entry is None else entry[0]

    def age(self, topic: Topic) -> float | None:
        """How long ago the newest decoded sample of a subscribed topic arrived.

        Args:
            topic: A topic this Node subscribed to.

        Returns:
            Seconds on the monotonic clock since it arrived (in the zenoh callback), or None when
            none arrived yet.
        """
        entry = self._latest.get(self._subscribed(topic))
        return None if entry is None else time.monotonic() - entry[1]

    def stale(self, topic: Topic) -> bool:
        """Whether a subscribed topic is stale by its own rule (:meth:`Topic.is_stale`).

        Args:
            topic: A topic this Node subscribed to.

        Returns:
            True when no sample decoded yet or the newest is older than ``topic.stale_after``.
        """
        return topic.is_stale(self.age(topic))

    def replace_handler(self, topic: Topic, handler: Callable[[Any], None]) -> Callable[[Any], None]:
        """Give a subscribed topic a new handler (a benchmark's tap that wraps the service's own).

        Args:
            topic: A topic this Node subscribed to (the first subscription of it, if several).
            handler: Called with each decoded message from now on, on the service thread.

        Returns:
            The handler it replaces.
        """
        inbox = next((i for i in self._inboxes if i.topic == topic), None)
        if inbox is None:
            raise ValueError(f"{self.name} does not subscribe to {topic.name}")
        previous, inbox.handler = inbox.handler, handler
        return previous

    def _subscribed(self, topic: Topic) -> Topic:
        if not any(inbox.topic == topic for inbox in self._inboxes):
            raise ValueError(f"{self.name} does not subscribe to {topic.name}")
        return topic

    def publisher(self, topic: Topic, car: str | None = None) -> Publisher:
        """A typed publisher on ``topic``; what it sends counts in this Node's health ``outputs``.

        Args:
            topic: The topic (its key under this Node's car).
            car: Another car's key instead (an observer's e-stop for the car it watches).

        Returns:
            The publisher.
        """
        return Publisher(self, topic, car=car)

    def every(self, period: float, fn: Callable[[], None]) -> _Timer:
        """Call ``fn`` on the service thread every ``period`` seconds.

        Args:
            period: Seconds between calls (change the returned timer's ``.period`` live).
            fn: Called with no arguments; an exception it raises is logged, not fatal.

        Returns:
            The timer.
        """
        timer = _Timer(period, fn, time.monotonic() + period)
        self._timers.append(timer)
        return timer

    def announce(self) -> None:
        """Declare this service alive (``alive/<name>``); a second call does nothing."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(alive_key(self.car, self.name))

    def log(self, text: str, level: str = "info", publish: bool = True) -> None:
        """Print one line prefixed with the service's name (the launcher writes it to the
        service's log file) and, unless ``publish`` is False, send it on ``log/<name>`` within the
        rate limit (from the service thread, within 0.1 s; callable from any thread).

        Args:
            text: The line (every line of a multi-line text is printed; one message carries it).
            level: "info", "warning" or "error" (``LogLine.level``).
            publish: False for a line that must stay in the log file (a secret, e.g. the
                dashboard's operator token).
        """
        print(f"[{self.name}] {text}", flush=True)
        if publish:
            self._log_sender.offer(text, level)

    def _send_log(self) -> None:
        """Send the lines printed since the last call (the service thread's 10 Hz timer)."""
        if self._log_pub is None:
            return
        for p in self._log_sender.drain():
            line = LogLine(service=self.name, wall_time=p.wall_time, seq=p.seq, level=p.level, text=p.text, suppressed=p.suppressed)
            self._log_pub.put(line)
            self._log_history.append(line)

    def _on_log_query(self, query: zenoh.Query) -> None:
        with self._wake:
            self._log_queries.append(query)
            self._wake.notify()

    def _answer_log_query(self, query: zenoh.Query) -> None:
        """A reader that started late asks for the recent lines: one reply per line, oldest first."""
        key = log_key(self.car, self.name)
        try:
            for line in list(self._log_history):
                query.reply(key, encode(line))
        except Exception as exc:
            self._last_error = f"log query failed: {exc!r}"
        finally:
            query.drop()

    def error(self, reason: str) -> None:
        """Record and log a fault that is not a refused input (health's ``last_error``, nothing
        counted), e.g. a state file that could not be written.

        Args:
            reason: What went wrong.
        """
        self._last_error = reason
        self.log(reason, level="error")

    def reject(self, reason: str) -> None:
        """Count and log an input that was refused; the service keeps its last good state.

        Args:
            reason: Why, naming what is wrong (health's ``last_error``).
        """
        self._rejected += 1
        self._last_error = reason
        if self._rejected <= 20 or self._rejected % 100 == 0:
            self.log(f"rejected input ({self._rejected} so far): {reason}", level="warning")

    def set_params(self, change: dict[str, Any]) -> P:
        """Apply a change from inside the service (same validation and broadcast as a remote one).

        Args:
            change: Parameter names and their new values.

        Returns:
            The new parameters.

        Raises:
            ParamError: The change is refused (out of bounds, or ``on_params`` refused it).
        """
        assert self.params is not None
        old, new = self.params, self.params.merged(change)
        refusal = type(new).live_change_refusal(old, new)
        if refusal:
            first = next(name for name in new.START_TIME if getattr(old, name) != getattr(new, name))
            raise ParamError(f"{refusal} (e.g. --set {self.name}.{first}=...)")
        if self.on_params:
            # The service applies the change first: if it cannot (a ValueError, e.g. a start pose
            # inside a wall), the change is refused with that reason and nothing changes.
            try:
                self.on_params(old, new)
            except ParamError:
                raise
            except ValueError as exc:
                raise ParamError(str(exc)) from None
        self.params = new
        self._params_state.put(self._param_reply(True).model_dump_json())
        return new

    # --- the service thread ---------------------------------------------------------------

    def spin_once(self, timeout: float) -> None:
        """Wait for input or a timer, then handle everything pending (on the calling thread).

        Args:
            timeout: The longest wait, seconds.
        """
        now = time.monotonic()
        next_due = min((t.due for t in self._timers), default=now + timeout)
        wait = max(0.0, min(timeout, next_due - now))
        if self._keep_warm:
            wait = min(wait, self._keep_warm)
        with self._wake:
            if not self._has_pending():
                self._wake.wait(wait)
            # Handle samples in the order they arrived, across topics: a service that reads two
            # inputs (safety: scans and drive/out) sees them as they happened.
            pending = [(received, i, inbox, payload) for i, inbox in enumerate(self._inboxes) for payload, received in inbox.pending]
            for inbox in self._inboxes:
                inbox.pending.clear()
            queries = list(self._queries)
            self._queries.clear()
            log_queries = list(self._log_queries)
            self._log_queries.clear()
        for query in queries:
            self._handle_query(query)
        for query in log_queries:
            self._answer_log_query(query)
        pending.sort(key=lambda item: (item[0], item[1]))
        for received, _, inbox, payload in pending:
            self._dispatch(inbox, payload, received)
        now = time.monotonic()
        for timer in self._timers:
            if now >= timer.due:
                timer.due = max(timer.due + timer.period, now)
                try:
                    timer.fn()
                except Exception as exc:  # a bad timer must not kill the service
                    self._last_error = f"timer {getattr(timer.fn, '__name__', timer.fn)}: {exc!r}"
                    self.log(self._last_error)

    def next_due(self) -> float:
        """When this Node's next timer is due (monotonic s; inf without timers)."""
        return min((t.due for t in self._timers), default=float("inf"))

    def has_pending(self) -> bool:
        """Input, a query or a timer waiting to be handled now (a thread serving several Nodes)."""
        return self._has_pending() or time.monotonic() >= self.next_due()

    def _has_pending(self) -> bool:
        return bool(self._queries) or bool(self._log_queries) or any(inbox.pending for inbox in self._inboxes)

    def _dispatch(self, inbox: _Inbox, payload: bytes, received: float) -> None:
        started = time.monotonic()
        try:
            message = inbox.decoder(payload) if inbox.decoder else decode(payload, inbox.topic.message)
        except (DecodeError, ValueError) as exc:
            self.reject(f"{inbox.topic.name}: {exc}")
            return
        self._arrivals.append(received)
        self._latest[inbox.topic] = (message, received)
        name = inbox.topic.name
        self._input_counts[name] = self._input_counts.get(name, 0) + 1
        if self._fault_delay:
            time.sleep(self._fault_delay)
        self.current_received = received
        try:
            inbox.handler(message)
        except Exception as exc:
            self.reject(f"{inbox.topic.name}: handler failed on this message: {exc!r}")
            return
        self._processed += 1
        done = time.monotonic()
        self._latencies.append(done - received)
        if self.trace is not None:
            self.trace.append((inbox.topic.name, getattr(message, "seq", -1), received, started, done))

    def run(self) -> None:
        """Serve until SIGINT/SIGTERM or ``stop_event``; then close everything."""
        self.install_signal_handlers()
        self.log(f"running (car {self.car}, pid {os.getpid()}, zenoh {self.settings.mode})")
        try:
            while not self.stop_event.is_set():
                self.spin_once(0.05)
        finally:
            self.close()

    def install_signal_handlers(self) -> None:
        """On the main thread: SIGINT and SIGTERM stop the Node (``run`` does this itself)."""
        if threading.current_thread() is threading.main_thread():
            supervision.on_signals((signal.SIGINT, signal.SIGTERM), self._on_stop_signal)  # on a thread, not in a handler

    def _on_stop_signal(self, _signum: int) -> None:
        self.stop_event.set()
        supervision.on_stop_signal(self.log)  # SIGTERM from the launcher's death: end within ORPHAN_EXIT_S

    def close(self) -> None:
        """Stop, write the trace (if any) and close the session, or with a shared or given session
        undeclare what this Node declared and leave the session to its owner (``on_close`` first)."""
        if self.on_close is not None:
            self.on_close()
        if self.trace is not None and self._trace_dir:
            self._write_trace()
        self.stop_event.set()
        try:
            self._send_log()  # the last lines (e.g. why it stops) before the session goes
        except Exception:
            pass
        try:
            if self._token is not None:
                self._token.undeclare()
            if not self._owns_session:
                for d in self._declared:
                    try:
                        d.undeclare()  # the session lives on for the other nodes on it
                    except Exception:
                        pass  # undeclared already (a shell that closes its own subscribers)
                self._declared = []
                if self._shared is not None:
                    shared, self._shared = self._shared, None
                    shared.release()
            else:
                self.session.close()
        except Exception:
            pass

    def _write_trace(self) -> None:
        try:
            path = os.path.join(self._trace_dir, f"{self.name}.json")
            with open(path, "w") as f:
                json.dump(list(self.trace), f)
        except OSError as exc:
            self.log(f"could not write the trace: {exc}")
        self.trace = None  # once

    # --- parameters -----------------------------------------------------------------------

    def _on_query(self, query: zenoh.Query) -> None:
        with self._wake:
            self._queries.append(query)
            self._wake.notify()

    def _param_reply(self, ok: bool, reason: str = "") -> ParamReply:
        values = self.params.model_dump(mode="json") if self.params is not None else {}
        return ParamReply(service=self.name, ok=ok, values=values, reason=reason)

    def _handle_query(self, query: zenoh.Query) -> None:
        key = params_key(self.car, self.name)
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            if not raw.strip():
                query.reply(key, self._param_reply(True).model_dump_json())
                return
            try:
                change = json.loads(raw)
            except (ValueError, UnicodeDecodeError) as exc:
                raise ParamError(f"not JSON: {exc}") from None
            self.set_params(change)
            self.log(f"parameters changed: {change}")
            query.reply(key, self._param_reply(True).model_dump_json())
        except ParamError as exc:
            self.reject(f"parameter change refused: {exc}")
            query.reply_err(self._param_reply(False, str(exc)).model_dump_json())
        except Exception as exc:
            self.reject(f"parameter query failed: {exc!r}")
            try:
                query.reply_err(self._param_reply(False, repr(exc)).model_dump_json())
            except Exception:
                pass
        finally:
            query.drop()

    # --- health ---------------------------------------------------------------------------

    def health(self) -> ServiceHealth:
        """This service's health now (published every second on ``health/<name>``).

        Returns:
            Its input rate, handling latency, counts of processed, rejected and dropped inputs,
            the last error, and the inputs handled and outputs sent per topic, with the
            service's own fields from ``health_extra``.
        """
        arrivals = list(self._arrivals)
        rate = 0.0
        if len(arrivals) >= 2 and time.monotonic() - arrivals[-1] < 2.0:
            rate = (len(arrivals) - 1) / max(arrivals[-1] - arrivals[0], 1e-9)
        lat = np.array(self._latencies) * 1e3 if self._latencies else np.zeros(1)
        health = ServiceHealth(
            service=self.name, pid=os.getpid(), host=socket.gethostname(), wall_time=time.time(),
            uptime=time.monotonic() - self._started, rate_hz=rate, latency_ms_p50=float(np.median(lat)),
            latency_ms_max=float(lat.max()), processed=self._processed, rejected=self._rejected,
            dropped=self._dropped, last_error=self._last_error, inputs=dict(self._input_counts), outputs=dict(self._output_counts),
            listening=listening_endpoints(),
        )
        return health if self.health_extra is None else health.model_copy(update=self.health_extra())

    def _publish_health(self) -> None:
        self._health.put(self.health())
