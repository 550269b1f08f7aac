"""``wallfollow record``: every ``wf/<car>/**`` sample of a running stack into an MCAP file.

The zenoh callback only queues (key, payload, receive time); the calling thread writes, so a slow
disk never stalls zenoh. Log time is the wall clock at receipt (ns), which replay uses for pacing.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import zenoh

from schemas.topics import ROOT
from services.recorder.mcap_file import RecordingWriter
from services.runtime.client import StackClient
from services.runtime.zenoh_config import ZenohSettings


@dataclass
class RecordStats:
    path: str
    seconds: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)
    mirror_errors: int = 0

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def record(settings: ZenohSettings, path: str, duration: float | None = None, json_mirror: bool = True,
           stop: threading.Event | None = None, until: Callable[[dict[str, int]], bool] | None = None,
           on_start: Callable[[], None] | None = None) -> RecordStats:
    """Record until ``duration`` seconds pass, ``stop`` is set or ``until(counts)`` is true."""
    stop = stop or threading.Event()
    queue: collections.deque = collections.deque()
    wake = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        queue.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))
        wake.set()

    stats = RecordStats(path)
    with open(path, "wb") as f, StackClient(settings) as client:
        writer = RecordingWriter(f, json_mirror=json_mirror)
        sub = client.session.declare_subscriber(f"{ROOT}/{client.car}/**", on_sample)
        started = time.monotonic()
        if on_start is not None:
            on_start()
        try:
            while not stop.is_set():
                wake.wait(0.1)
                wake.clear()
                while queue:
                    writer.add(*queue.popleft())
                if duration is not None and time.monotonic() - started >= duration:
                    break
                if until is not None and until(writer.counts):
                    break
        finally:
            sub.undeclare()
            while queue:
                writer.add(*queue.popleft())
            writer.finish()
        stats.seconds = time.monotonic() - started
        stats.counts = dict(writer.counts)
        stats.mirror_errors = writer.mirror_errors
    return stats
