"""Per-topic traffic as the dashboard measures it: rate (Hz), mean message size (bytes), age of
the newest sample, and the newest payload for a raw view. Pure: no viser, no zenoh; the
dashboard's zenoh callback calls :meth:`TopicStats.record` (cheap: a time, a length, a reference),
and the page asks :meth:`TopicStats.summary` and :func:`message_fields`.
"""

from __future__ import annotations

import collections
import json
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel

WINDOW_S = 2.0
"""Rate and mean size are measured over the samples of the last this many seconds."""
MAX_SAMPLES = 1000
"""At most this many (time, size) pairs kept per topic (a 40 Hz topic holds 80)."""
MAX_ITEMS = 12
"""A long array in the raw view shows its first this many values and its length."""


@dataclass(frozen=True)
class Summary:
    name: str
    count: int
    """Samples seen since the dashboard started."""
    rate_hz: float
    """Over the last WINDOW_S (0 with fewer than two samples in it)."""
    mean_bytes: float
    """Mean payload size over the last WINDOW_S (the newest sample's when fewer arrived); NaN if none ever."""
    age_s: float | None
    """Since the newest sample; None when none came."""


class TopicStats:
    """Thread-safe: ``record`` from any thread, ``summary``/``last_payload`` from the page's."""

    def __init__(self, window_s: float = WINDOW_S) -> None:
        self.window_s = window_s
        self._lock = threading.Lock()
        self._seen: dict[str, collections.deque] = {}
        self._count: dict[str, int] = {}
        self._last: dict[str, tuple[float, bytes]] = {}

    def record(self, name: str, payload: bytes, now: float) -> None:
        """One sample of topic ``name`` of ``len(payload)`` bytes arrived at ``now`` (monotonic s)."""
        with self._lock:
            seen = self._seen.get(name)
            if seen is None:
                seen = self._seen[name] = collections.deque(maxlen=MAX_SAMPLES)
            seen.append((now, len(payload)))
            self._count[name] = self._count.get(name, 0) + 1
            self._last[name] = (now, payload)

    def clear(self) -> None:
        """Forget every topic's samples (the page now shows another car)."""
        with self._lock:
            self._seen.clear()
            self._count.clear()
            self._last.clear()

    def summary(self, name: str, now: float) -> Summary:
        with self._lock:
            seen = self._seen.get(name)
            if not seen:
                return Summary(name, 0, 0.0, math.nan, None)
            while len(seen) > 1 and seen[0][0] < now - self.window_s:
                seen.popleft()
            recent = [(t, n) for t, n in seen if t >= now - self.window_s]
            count, last_t = self._count[name], seen[-1][0]
            last_n = seen[-1][1]
        rate = (len(recent) - 1) / max(recent[-1][0] - recent[0][0], 1e-9) if len(recent) >= 2 else 0.0
        mean = float(np.mean([n for _, n in recent])) if recent else float(last_n)
        return Summary(name, count, rate, mean, max(0.0, now - last_t))  # a sample may land after ``now`` was read

    def last_payload(self, name: str) -> tuple[float, bytes] | None:
        """(arrival time, payload) of the newest sample of ``name``, None when none came."""
        with self._lock:
            return self._last.get(name)


def _plain(value: Any, max_items: int) -> Any:
    """JSON-ready: arrays and long lists cut to their first ``max_items`` values plus a note of
    their length, non-finite floats as text, nested models and dicts walked."""
    if isinstance(value, BaseModel):
        value = value.model_dump(mode="python")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, dict):
        return {str(k): _plain(v, max_items) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        items = [_plain(v, max_items) for v in value[:max_items]]
        if len(value) > max_items:
            items.append(f"… {len(value)} values in all")
        return items
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return _plain(value.item(), max_items)
    return value


def message_fields(message: BaseModel, max_items: int = MAX_ITEMS) -> dict:
    """A decoded message's fields as plain JSON values (long arrays cut, NaN as "nan")."""
    return _plain(message, max_items)


def message_json(message: BaseModel, max_items: int = MAX_ITEMS) -> str:
    """:func:`message_fields` as indented JSON text (the raw view)."""
    return json.dumps(message_fields(message, max_items), indent=1, ensure_ascii=False)
