"""A client of a running stack: parameters, liveliness, health and typed topic taps.

Used by the CLI (``wallfollow params``/``status``), the dashboard, tests and benchmarks.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from typing import Any, Callable, TypeVar

import zenoh
from pydantic import BaseModel

from schemas.codec import DecodeError, decode, encode
from schemas.messages import ParamReply, ServiceHealth
from schemas.topics import Topic, alive_key, health_key, params_key, params_state_key
from services.runtime.zenoh_config import ZenohSettings, open_session

M = TypeVar("M", bound=BaseModel)


def query_params(session: zenoh.Session, car: str, service: str, change: dict | None, timeout: float = 2.0) -> ParamReply:
    """The parameter protocol: no payload reads the values, a JSON object asks for a change; the
    reply is ok with the values, or not ok with the service's reason (or "no answer")."""
    payload = json.dumps(change).encode() if change is not None else None
    for reply in session.get(params_key(car, service), payload=payload, timeout=timeout):
        if reply.ok is not None:
            return ParamReply.model_validate_json(reply.ok.payload.to_bytes())
        raw = reply.err.payload.to_bytes()
        try:
            return ParamReply.model_validate_json(raw)
        except ValueError:
            return ParamReply(service=service, ok=False, reason=raw.decode("utf-8", "replace"))
    return ParamReply(service=service, ok=False, reason=f"no answer from {service} within {timeout} s (is it running?)")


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


class StackClient:
    def __init__(self, settings: ZenohSettings | None = None) -> None:
        self.settings = settings or ZenohSettings.from_env()
        if self.settings.mode == "peer":
            self.settings.listen = self.settings.listen or ["tcp/127.0.0.1:0"]
        self.car = self.settings.car
        self.session = open_session(self.settings)
        self._declared: list = []

    def __enter__(self) -> "StackClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        try:
            self.session.close()
        except Exception:
            pass

    # --- topics ---------------------------------------------------------------------------

    def tap(self, topic: Topic, on_message: Callable[[Any], None] | None = None, maxlen: int = 100_000) -> Tap:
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
        pub = self.session.declare_publisher(topic.key(self.car), express=True)
        self._declared.append(pub)
        return lambda message: pub.put(encode(message))

    def publisher_raw(self, topic: Topic):
        """Publish arbitrary bytes on a topic (fuzzing, replay of recorded payloads)."""
        pub = self.session.declare_publisher(topic.key(self.car), express=True)
        self._declared.append(pub)
        return lambda payload: pub.put(payload)

    # --- parameters -----------------------------------------------------------------------

    def get_params(self, service: str, timeout: float = 2.0) -> ParamReply:
        return query_params(self.session, self.car, service, None, timeout)

    def set_params(self, service: str, change: dict[str, Any], timeout: float = 2.0) -> ParamReply:
        """Ask ``service`` to apply ``change``; the reply says ok with the new values, or why not."""
        return query_params(self.session, self.car, service, change, timeout)

    def on_params_state(self, callback: Callable[[ParamReply], None]) -> None:
        """Follow parameter changes of every service (made from anywhere)."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(ParamReply.model_validate_json(sample.payload.to_bytes()))
            except ValueError:
                pass

        self._declared.append(self.session.declare_subscriber(params_state_key(self.car, "*"), on_sample))

    # --- liveliness and health ------------------------------------------------------------

    def alive(self, timeout: float = 1.0) -> list[str]:
        names = []
        for reply in self.session.liveliness().get(alive_key(self.car, "*"), timeout=timeout):
            if reply.ok is not None:
                names.append(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return sorted(set(names))

    def wait_alive(self, names: list[str], timeout: float = 30.0) -> list[str]:
        """Block until all ``names`` hold liveliness tokens; return those still missing."""
        deadline = time.monotonic() + timeout
        missing = list(names)
        while time.monotonic() < deadline:
            missing = sorted(set(names) - set(self.alive()))
            if not missing:
                return []
            time.sleep(0.2)
        return missing

    def health(self, wait: float = 1.5) -> dict[str, ServiceHealth]:
        seen: dict[str, ServiceHealth] = {}

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                h = decode(sample.payload.to_bytes(), ServiceHealth)
            except DecodeError:
                return
            seen[h.service] = h

        sub = self.session.declare_subscriber(health_key(self.car, "*"), on_sample)
        time.sleep(wait)
        sub.undeclare()
        return dict(seen)
