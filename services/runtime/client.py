"""A client of a running stack: parameters, liveliness, health and typed topic taps.

Used by the CLI (``wallfollow params``/``status``/``record``/``replay``), the dashboard, tests and
benchmarks.

Asking a service is two steps. First, is it there: its liveliness token (``alive/<service>``). A
zenoh *client* session asks its router (or the stack's rendezvous peer), which holds every token,
so the answer is definitive at once; a *peer* session learns the other peers by gossip after it
opens, so it waits for the token up to ``DISCOVERY_S`` after opening before calling a service not
running. Second, the query itself, retried within a bounded total: a fresh session's first query
can find no route yet (zenoh then ends it at once, with no reply), and a busy service answers late.
Each outcome says which it was: answered, refused, not running, or alive but no answer (slow).
"""

from __future__ import annotations

import collections
import json
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, TypeVar

import zenoh
from pydantic import BaseModel

from schemas.codec import DecodeError, decode, encode
from schemas.messages import ParamReply, ServiceHealth
from schemas.topics import Topic, alive_key, health_key, params_key
from services.runtime.zenoh_config import ZenohSettings, open_session

M = TypeVar("M", bound=BaseModel)

QUERY_TOTAL_S = 5.0
"""Longest a parameter query to a live service is tried (all attempts together)."""
DISCOVERY_S = 0.8
"""A peer session takes a service whose token has not reached it this long after opening as not
running (gossip connects a fresh peer to the stack's peers in ~10-150 ms on one host)."""
RETRY_S = 0.05
"""First pause before re-sending a query that zenoh ended at once for want of a route (doubling)."""
ROUTE_S = 1.0
"""How long such queries are re-sent to a service that holds its token: its queryable follows the
token within milliseconds, so past this the query is not being taken (e.g. access control)."""

OK, REFUSED, NOT_RUNNING, NO_ANSWER = "ok", "refused", "not running", "no answer"


@dataclass
class ParamAnswer:
    """A parameter query's reply and how it ended: ``OK``, ``REFUSED`` (the service gave its
    reason), ``NOT_RUNNING`` (no liveliness token) or ``NO_ANSWER`` (alive, but no reply in time)."""

    reply: ParamReply
    outcome: str
    seconds: float = 0.0
    attempts: int = 0


def ask_params(session: zenoh.Session, car: str, service: str, change: dict | None, timeout: float = QUERY_TOTAL_S,
               alive: Callable[[], bool] | None = None) -> ParamAnswer:
    """The parameter protocol: no payload reads the values, a JSON object asks for a change; the
    reply is ok with the values, or not ok with the service's reason.

    ``alive()`` (e.g. "its liveliness token is held") is asked before every attempt: false ends
    the call at once as not running. ``timeout`` bounds all attempts together."""
    payload = json.dumps(change).encode() if change is not None else None
    key = params_key(car, service)
    start = time.monotonic()
    deadline = start + timeout
    attempts = 0
    timed_out = False
    unrouted_since: float | None = None
    pause = RETRY_S

    def done(reply: ParamReply, outcome: str) -> ParamAnswer:
        return ParamAnswer(reply, outcome, time.monotonic() - start, attempts)

    while True:
        if alive is not None and not alive():
            return done(ParamReply(service=service, ok=False, reason=(
                f"no answer from {service}: it is not running (no liveliness token {alive_key(car, service)})")), NOT_RUNNING)
        left = deadline - time.monotonic()
        if left <= 0:
            break
        attempts += 1
        for reply in session.get(key, payload=payload, timeout=left):
            if reply.ok is not None:
                return done(ParamReply.model_validate_json(reply.ok.payload.to_bytes()), OK)
            raw = reply.err.payload.to_bytes()
            if raw == b"Timeout":  # zenoh's own error when the query's time is up
                timed_out = True
                continue
            try:
                return done(ParamReply.model_validate_json(raw), REFUSED)
            except ValueError:
                return done(ParamReply(service=service, ok=False, reason=raw.decode("utf-8", "replace")), REFUSED)
        now = time.monotonic()
        if timed_out or now >= deadline:
            break
        unrouted_since = unrouted_since if unrouted_since is not None else now  # ended at once: no route (yet)
        if now - unrouted_since >= ROUTE_S:
            break
        time.sleep(min(pause, max(0.0, deadline - now)))
        pause = min(0.25, pause * 2)
    if timed_out:
        why = f"within {timeout:g} s: " + ("it is alive but slow (busy or overloaded)" if alive is not None else "is it running?")
    elif alive is None:
        why = f"(no route to its parameters in {attempts} tries: is it running?)"
    else:
        why = (f"in {attempts} tries over {time.monotonic() - start:.1f} s: it holds its liveliness token but no queryable "
               "took the query (not declared yet, or refused by access control)")
    return done(ParamReply(service=service, ok=False, reason=f"no answer from {service} {why}"), NO_ANSWER)


def query_params(session: zenoh.Session, car: str, service: str, change: dict | None, timeout: float = QUERY_TOTAL_S,
                 alive: Callable[[], bool] | None = None) -> ParamReply:
    """``ask_params``' reply alone."""
    return ask_params(session, car, service, change, timeout, alive).reply


class StackUnreachable(RuntimeError):
    """Nothing answered on the endpoints a client session must connect to."""


class Tap:
    """Records every decoded sample of a topic with its receive time (monotonic)."""

    def __init__(self, maxlen: int = 100_000) -> None:
        self.samples: collections.deque = collections.deque(maxlen=maxlen)
        self.rejected = 0
        self.event = threading.Event()

    @property
    def latest(self) -> Any:
        return self.samples[-1][1] if self.samples else None

    def messages(self) -> list:
        return [m for _, m in list(self.samples)]


def _open(settings: ZenohSettings, open_timeout: float | None) -> zenoh.Session:
    """``open_session``, but a client gives up after ``open_timeout`` s with a plain message."""
    if open_timeout is None or settings.mode != "client":
        return open_session(settings)
    deadline = time.monotonic() + open_timeout
    delay = 0.1
    while True:
        try:
            return zenoh.open(settings.zenoh_config())
        except zenoh.ZError as exc:
            if time.monotonic() + delay > deadline:
                raise StackUnreachable(f"nothing answers on {', '.join(settings.connect)} (is `wallfollow up` or a router "
                                       f"running there?): {str(exc).split(' at ')[0]}") from None
            time.sleep(delay)
            delay = min(0.5, delay * 2)


class StackClient:
    """A zenoh session onto a running stack (one car): taps, publishers, parameters, liveliness
    and health. Use it as a context manager, or call :meth:`close`.

    Args:
        settings: Where the stack is and which car (default: ``ZenohSettings.from_env()``). A peer
            session with no ``listen`` endpoint listens on an ephemeral localhost port.
        open_timeout: Client mode only: give up opening after this many seconds with
            ``StackUnreachable`` instead of waiting for the router (None: wait).
    """

    def __init__(self, settings: ZenohSettings | None = None, open_timeout: float | None = None) -> None:
        self.settings = settings or ZenohSettings.from_env()
        if self.settings.mode == "peer":
            self.settings.listen = self.settings.listen or ["tcp/127.0.0.1:0"]
        self.car = self.settings.car
        self.session = _open(self.settings, open_timeout)
        self._opened = time.monotonic()
        self._declared: list = []
        self._tokens: set[str] = set()
        self._tokens_changed = threading.Condition()
        if self.settings.mode != "client":
            # A peer hears tokens as gossip connects it to each service. (A client asks its router
            # instead: a liveliness get right after declaring this subscriber comes back empty.)
            self._declared.append(self.session.liveliness().declare_subscriber(alive_key(self.car, "*"), self._on_token, history=True))

    def __enter__(self) -> "StackClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the session (which undeclares every tap and publisher); never raises."""
        try:
            self.session.close()
        except Exception:
            pass

    # --- topics ---------------------------------------------------------------------------

    def tap(self, topic: Topic, on_message: Callable[[Any], None] | None = None, maxlen: int = 100_000) -> Tap:
        """Record every sample of ``topic`` (this client's car) from now on.

        Args:
            topic: The topic; its samples are decoded as ``topic.message``.
            on_message: Also called with each decoded message, on zenoh's thread (store and
                return; no zenoh call from it).
            maxlen: Keep at most this many samples (the oldest go first).

        Returns:
            The ``Tap``: ``samples`` as (monotonic receive time, message), ``latest``,
            ``rejected`` (payloads that did not decode) and ``event`` (set on each sample).
        """
        tap = Tap(maxlen)

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                message = decode(sample.payload.to_bytes(), topic.message)
            except DecodeError:
                tap.rejected += 1
                return
            tap.samples.append((time.monotonic(), message))
            tap.event.set()
            if on_message is not None:
                on_message(message)

        self._declared.append(self.session.declare_subscriber(topic.key(self.car), on_sample))
        return tap

    def publisher(self, topic: Topic):
        """A publisher of typed messages on ``topic`` (this client's car).

        Args:
            topic: The topic; messages are encoded with the wire codec.

        Returns:
            ``put(message)``: encodes and sends one message (express: no batching).
        """
        pub = self.session.declare_publisher(topic.key(self.car), express=True)
        self._declared.append(pub)
        return lambda message: pub.put(encode(message))

    def publisher_raw(self, topic: Topic):
        """A publisher of arbitrary bytes on ``topic`` (fuzzing, replay of recorded payloads).

        Args:
            topic: The topic (its key under this client's car).

        Returns:
            ``put(payload)``: sends the bytes as they are.
        """
        pub = self.session.declare_publisher(topic.key(self.car), express=True)
        self._declared.append(pub)
        return lambda payload: pub.put(payload)

    # --- parameters -----------------------------------------------------------------------

    def ask(self, service: str, change: dict[str, Any] | None = None, timeout: float = QUERY_TOTAL_S) -> ParamAnswer:
        """Read or change ``service``'s parameters, saying how the query ended.

        Args:
            service: The service's name (its ``params/<service>`` queryable).
            change: A partial parameter object to apply, or None to read the current values.
            timeout: Bound on the whole call, retries included, s.

        Returns:
            A ``ParamAnswer``: the ``ParamReply`` and the outcome (``OK``, ``REFUSED``,
            ``NOT_RUNNING`` or ``NO_ANSWER``), with the seconds and attempts it took.
        """
        return ask_params(self.session, self.car, service, change, timeout, alive=lambda: self.is_alive(service))

    def get_params(self, service: str, timeout: float = QUERY_TOTAL_S) -> ParamReply:
        """``service``'s current parameters.

        Args:
            service: The service's name.
            timeout: Bound on the whole call, s.

        Returns:
            The ``ParamReply``: ``ok`` and ``values``, or ``ok=False`` and the ``reason`` (not
            running, no answer).
        """
        return self.ask(service, None, timeout).reply

    def set_params(self, service: str, change: dict[str, Any], timeout: float = QUERY_TOTAL_S) -> ParamReply:
        """Ask ``service`` to apply ``change``.

        Args:
            service: The service's name.
            change: A partial parameter object, merged onto the current values and validated as a
                whole (all or nothing).
            timeout: Bound on the whole call, s.

        Returns:
            The ``ParamReply``: ``ok`` with the new ``values``, or ``ok=False`` and the ``reason``
            (refused, not running, no answer).
        """
        return self.ask(service, change, timeout).reply

    # --- liveliness and health ------------------------------------------------------------

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._tokens_changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._tokens.add(name)
            else:
                self._tokens.discard(name)
            self._tokens_changed.notify_all()

    def _liveliness_get(self, name: str, timeout: float = 1.0) -> list[str]:
        names = []
        for reply in self.session.liveliness().get(alive_key(self.car, name), timeout=timeout):
            if reply.ok is not None:
                names.append(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return names

    def is_alive(self, service: str) -> bool:
        """Whether ``service`` holds its liveliness token.

        A client session asks its router (definitive at once); a peer session waits for the token
        until ``DISCOVERY_S`` after it opened.

        Args:
            service: The service's name.

        Returns:
            True when its token is alive.
        """
        with self._tokens_changed:
            if service in self._tokens:
                return True
        if self.settings.mode == "client":
            return service in self._liveliness_get(service)
        with self._tokens_changed:
            return self._tokens_changed.wait_for(lambda: service in self._tokens, timeout=max(0.0, self._opened + DISCOVERY_S - time.monotonic()))

    def alive(self, timeout: float = 1.0) -> list[str]:
        """Every service holding a liveliness token (a peer session first lets discovery finish).

        Args:
            timeout: How long the liveliness query waits for replies, s.

        Returns:
            Their names, sorted.
        """
        if self.settings.mode != "client":
            time.sleep(max(0.0, self._opened + DISCOVERY_S - time.monotonic()))
        with self._tokens_changed:
            held = set(self._tokens)
        return sorted(held | set(self._liveliness_get("*", timeout)))

    def wait_alive(self, names: list[str], timeout: float = 30.0) -> list[str]:
        """Block until every one of ``names`` holds its liveliness token, or ``timeout``.

        Args:
            names: Service names.
            timeout: Longest wait, s.

        Returns:
            The names still missing (sorted; empty when all are alive).
        """
        deadline = time.monotonic() + timeout
        missing = list(names)
        while time.monotonic() < deadline:
            missing = sorted(set(names) - set(self.alive()))
            if not missing:
                return []
            time.sleep(0.2)
        return missing

    def health(self, wait: float = 1.5, until: Callable[[dict[str, ServiceHealth]], bool] | None = None) -> dict[str, ServiceHealth]:
        """Listen to ``health/*`` for a while.

        Args:
            wait: How long to listen, s (services publish health about once a second).
            until: Stop sooner once ``until(seen)`` is true (called after each sample).

        Returns:
            {service name: its newest ``ServiceHealth``} for every service heard.
        """
        seen: dict[str, ServiceHealth] = {}
        heard = threading.Event()

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                h = decode(sample.payload.to_bytes(), ServiceHealth)
            except DecodeError:
                return
            seen[h.service] = h
            heard.set()

        sub = self.session.declare_subscriber(health_key(self.car, "*"), on_sample)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            heard.wait(max(0.0, deadline - time.monotonic()))
            heard.clear()
            if until is not None and until(dict(seen)):
                break
        sub.undeclare()
        return dict(seen)
