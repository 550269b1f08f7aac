"""Which cars are on the network and how each one is doing: the page's car overview.

A car is a namespace ``wf/<car>/``; it is found by its services' liveliness tokens
(``wf/<car>/alive/<service>``). For every car the overview keeps the newest raw payload of three
topics (the mux status for the e-stop latch, the controller state for its mode, drive/out for the
commanded speed), stored by zenoh callbacks and decoded only when the overview is drawn. Pure: no
viser, no zenoh, so the parsing and the rows are unit-tested without a network.

Should a router's access-control list refuse the wide (``wf/*/...``) subscriptions, they see
nothing: the overview then shows what the page's own (selected car) subscriptions give.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

from schemas.codec import DecodeError, decode
from schemas.topics import CONTROLLER_STATE, DRIVE_OUT, MUX_STATUS, ROOT

OVERVIEW = {"mux": MUX_STATUS, "controller": CONTROLLER_STATE, "drive_out": DRIVE_OUT}
"""The topics an overview row is made of, by the name the dashboard's LiveState uses."""
_BY_KEY_NAME = {topic.name: name for name, topic in OVERVIEW.items()}
FORBIDDEN = set("/*$?#")


class CarError(ValueError):
    """A car name that is no single key chunk (``wf/<car>/...``)."""


def check_car(name: str) -> str:
    """``name`` if it can be a car namespace, else CarError saying why."""
    if not isinstance(name, str) or not name:
        raise CarError("a car name must be a non-empty string")
    bad = sorted(FORBIDDEN & set(name))
    if bad:
        raise CarError(f"car name {name!r} contains {' '.join(bad)}: a car is one key chunk (wf/<car>/...)")
    return name


def parse_car_key(key: str) -> tuple[str, str] | None:
    """``'wf/car1/alive/mux'`` -> ``('car1', 'alive/mux')``; None for a key outside ``wf/<car>/<rest>``."""
    parts = str(key).split("/", 2)
    if len(parts) != 3 or parts[0] != ROOT or not parts[1] or not parts[2] or FORBIDDEN & set(parts[1]):
        return None
    return parts[1], parts[2]


@dataclass(frozen=True)
class CarRow:
    """One car of the overview."""

    car: str
    alive: tuple[str, ...]
    """The services holding a liveliness token, sorted."""
    speed: float | None
    """m/s: the speed the mux sends to the car (drive/out); None when not heard."""
    mode: str | None
    """The controller's mode (controller/state); None when not heard."""
    estop_latched: bool | None
    """The mux's e-stop latch (mux/status); None when not heard."""


def row_from(car: str, alive: set[str], latest: dict[str, Any]) -> CarRow:
    """A row from decoded messages (the LiveState names ``mux``, ``controller``, ``drive_out``)."""
    mux, ctrl, out = latest.get("mux"), latest.get("controller"), latest.get("drive_out")
    return CarRow(car, tuple(sorted(alive)), None if out is None else float(out.speed),
                  None if ctrl is None else (ctrl.mode or "?"), None if mux is None else bool(mux.estop_latched))


class CarDirectory:
    """Thread-safe: ``set_alive`` / ``offer`` from zenoh callbacks (store only), ``rows`` from the page."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._alive: dict[str, set[str]] = {}
        self._raw: dict[tuple[str, str], bytes] = {}
        self.rejected = 0
        """Overview payloads that did not decode (skipped)."""

    def set_alive(self, key: str, up: bool) -> None:
        """A liveliness sample on ``wf/<car>/alive/<service>`` (put: up, delete: gone)."""
        parsed = parse_car_key(key)
        if parsed is None or not parsed[1].startswith("alive/"):
            return
        car, service = parsed[0], parsed[1].split("/", 1)[1]
        with self._lock:
            services = self._alive.setdefault(car, set())
            if up:
                services.add(service)
            else:
                services.discard(service)

    def offer(self, key: str, payload: bytes) -> None:
        """A sample of an overview topic of any car (other keys are ignored)."""
        parsed = parse_car_key(key)
        if parsed is None or parsed[1] not in _BY_KEY_NAME:
            return
        with self._lock:
            self._raw[(parsed[0], _BY_KEY_NAME[parsed[1]])] = payload

    def forget(self, car: str) -> None:
        """Drop what is stored of ``car`` (nothing of it is alive any more)."""
        with self._lock:
            self._alive.pop(car, None)
            for k in [k for k in self._raw if k[0] == car]:
                del self._raw[k]

    def cars(self) -> list[str]:
        """Cars with at least one live service, sorted."""
        with self._lock:
            return sorted(c for c, s in self._alive.items() if s)

    def rows(self, known: dict[str, CarRow] | None = None, always: tuple[str, ...] = ()) -> list[CarRow]:
        """Every car seen alive, plus ``always`` (the default and the selected car, even when
        nothing of them is seen); ``known`` rows (the selected car's, from its own
        subscriptions) fill in what the wide subscriptions did not deliver."""
        known = known or {}
        with self._lock:
            alive = {c: set(s) for c, s in self._alive.items()}
            raw = dict(self._raw)
        names = sorted({c for c, s in alive.items() if s} | set(known) | set(always))
        out = []
        for car in names:
            latest: dict[str, Any] = {}
            for name, topic in OVERVIEW.items():
                payload = raw.get((car, name))
                if payload is None:
                    continue
                try:
                    latest[name] = decode(payload, topic.message)
                except (DecodeError, ValueError):
                    self.rejected += 1
            row = row_from(car, alive.get(car, set()), latest)
            k = known.get(car)
            if k is not None:
                row = CarRow(car, tuple(sorted(set(row.alive) | set(k.alive))),
                             k.speed if k.speed is not None else row.speed,
                             k.mode if k.mode is not None else row.mode,
                             k.estop_latched if k.estop_latched is not None else row.estop_latched)
            out.append(row)
        return out


def overview_markdown(rows: list[CarRow], selected: str) -> str:
    """The overview as a markdown table, the selected car marked; '' with no car at all."""
    if not rows:
        return ""
    lines = ["| car | alive | cmd speed [m/s] | mode | e-stop |", "|---|---|---:|---|---|"]
    for r in rows:
        name = f"**▶ {r.car}**" if r.car == selected else r.car
        alive = f"{len(r.alive)}: {', '.join(r.alive)}" if r.alive else "**none**"
        speed = "" if r.speed is None or not math.isfinite(r.speed) else f"{r.speed:.2f}"
        estop = "" if r.estop_latched is None else ("**LATCHED**" if r.estop_latched else "released")
        lines.append(f"| {name} | {alive} | {speed} | {r.mode or ''} | {estop} |")
    return "\n".join(lines)
