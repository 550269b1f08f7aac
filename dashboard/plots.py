"""Time series of a topic's numeric fields for the page's plots: which fields a message has and
in which unit (from the contract's field docs), a store of the last ``MAX_WINDOW_S`` of the
topics someone plots, and uPlot settings with one y axis per unit. Pure: no viser, no zenoh.
"""

from __future__ import annotations

import collections
import math
import re
import threading
import typing
from typing import Any, Callable

import numpy as np
from pydantic import BaseModel

MIN_WINDOW_S, MAX_WINDOW_S = 10.0, 300.0
"""The plot window, seconds: 10 s to 5 min."""
MAX_POINTS = 600
"""Points per series sent to a browser at most (longer windows are averaged in buckets)."""
MAX_PENDING = 20_000
"""Samples waiting to be decoded at most (the zenoh callback only queues them)."""
UNIT = re.compile(r"(?<![\w'/^])(m/s\^2|m/s\^3|m/s|rad/s|rad|ms|Hz|m|s)(?![\w/^])")
"""The units this repo writes in its field docs (tests/test_message_docs.py holds every field to one)."""
COLOURS = ("#14aa3c", "#2850e6", "#e6731e", "#b428b4", "#c81e1e", "#1eb4b4")


def unit_of(doc: str) -> str:
    """The first unit a field's doc names; "count" for a count or index; "" when none."""
    m = UNIT.search(doc or "")
    if m:
        return m.group(1)
    if re.search(r"\bunitless\b", doc or "", re.I):
        return "unitless"
    return "count" if re.search(r"\b(counts?|index)\b", doc or "", re.I) else ""


def _is_model(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def numeric_fields(model: type[BaseModel], prefix: str = "") -> list[tuple[str, str]]:
    """(dotted path, unit) of every scalar number (and flag) of ``model``, nested messages opened;
    arrays, lists and dicts are left out (the raw view shows them)."""
    out: list[tuple[str, str]] = []
    for name, info in model.model_fields.items():
        ann = info.annotation
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if typing.get_origin(ann) is typing.Union and len(args) == 1:
            ann = args[0]  # Optional[X]
        if typing.get_origin(ann) is typing.Annotated:
            ann = typing.get_args(ann)[0]
        if _is_model(ann):
            out += numeric_fields(ann, f"{prefix}{name}.")
        elif ann in (float, int) and name != "seq":
            out.append((prefix + name, unit_of(info.description or "")))
        elif ann is bool:
            out.append((prefix + name, "flag"))
    return out


def field_value(message: Any, path: str) -> float:
    """A dotted field of a message as a float (NaN when absent or None)."""
    value = message
    for part in path.split("."):
        value = getattr(value, part, None)
        if value is None:
            return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


class SeriesStore:
    """The last ``MAX_WINDOW_S`` of every numeric field of the watched topics, by arrival time.

    ``offer`` (any thread, e.g. a zenoh callback) only queues a watched topic's payload; ``ingest``
    (the page's thread) decodes what is queued; ``window`` gives the series to draw."""

    def __init__(self, fields_of: Callable[[str], list[tuple[str, str]]], decode: Callable[[str, bytes], Any],
                 keep_s: float = MAX_WINDOW_S) -> None:
        self._fields_of, self._decode, self.keep_s = fields_of, decode, keep_s
        self._lock = threading.Lock()
        self._watched: set[str] = set()
        self._pending: collections.deque = collections.deque(maxlen=MAX_PENDING)
        self._rows: dict[str, collections.deque] = {}
        self.rejected = 0

    def watch(self, name: str) -> None:
        with self._lock:
            self._watched.add(name)

    def offer(self, name: str, payload: bytes, now: float) -> None:
        if name in self._watched:  # a set lookup without the lock: a new watch may miss one sample
            self._pending.append((name, payload, now))

    def clear(self) -> None:
        """Forget every series and what is queued (the page now shows another car); the watched
        topics stay watched."""
        with self._lock:
            self._pending.clear()
            self._rows = {}

    def ingest(self) -> None:
        while True:
            try:
                name, payload, t = self._pending.popleft()
            except IndexError:
                break
            try:
                message = self._decode(name, payload)
            except ValueError:
                self.rejected += 1
                continue
            row = (t, *(field_value(message, path) for path, _ in self._fields_of(name)))
            rows = self._rows.setdefault(name, collections.deque())
            rows.append(row)
            while rows and rows[0][0] < t - self.keep_s:
                rows.popleft()

    def window(self, name: str, fields: list[str], now: float, seconds: float,
               max_points: int = MAX_POINTS) -> tuple[np.ndarray, list[np.ndarray]]:
        """(seconds before ``now``, one array per field) over the last ``seconds``, at most
        ``max_points`` points (averaged in equal-count buckets beyond)."""
        paths = [p for p, _ in self._fields_of(name)]
        cols = [paths.index(f) + 1 for f in fields]
        rows = [r for r in self._rows.get(name, ()) if r[0] >= now - seconds]
        if not rows:
            return np.zeros(0), [np.zeros(0) for _ in fields]
        a = np.asarray(rows, dtype=np.float64)
        t, ys = a[:, 0] - now, [a[:, c] for c in cols]
        if len(t) > max_points:
            edges = np.linspace(0, len(t), max_points + 1).astype(int)
            with np.errstate(invalid="ignore"):
                t = np.add.reduceat(t, edges[:-1]) / np.diff(edges)
                ys = [np.add.reduceat(y, edges[:-1]) / np.diff(edges) for y in ys]
        return t, ys


def uplot_config(fields: list[tuple[str, str]], seconds: float) -> dict:
    """uPlot series, scales and axes for ``fields`` [(path, unit)]: one y scale and axis per
    unit (the first on the left, the others on the right), labelled with the unit, and the x axis
    in seconds before now spanning the window."""
    units = list(dict.fromkeys(u or "value" for _, u in fields))
    series = [{"label": "t [s]"}] + [
        {"label": f"{path} [{u or 'value'}]", "stroke": COLOURS[i % len(COLOURS)], "width": 2, "scale": u or "value"}
        for i, (path, u) in enumerate(fields)]
    scales = {"x": {"time": False, "range": [-float(seconds), 0.0]}, **{u: {"auto": True} for u in units}}
    axes = [{"label": "seconds before now"}] + [
        {"scale": u, "label": u, "side": 3 if i == 0 else 1, "grid": {"show": i == 0}} for i, u in enumerate(units)]
    return {"series": tuple(series), "scales": scales, "axes": tuple(axes)}
