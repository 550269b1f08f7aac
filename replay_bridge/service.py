"""Replay bridge: a real recording in place of the sim bridge, so perception, controller and
safety run on real scans and the dashboard shows them. It publishes LaserScan on SCAN only (no car
moves, so drive/out goes nowhere and there is no ground truth)."""

from __future__ import annotations

import time
from typing import Any

from schemas.params import ReplayParams
from schemas.topics import SCAN
from replay_bridge.recordings import Recording, RecordingError, read
from replay_bridge.pacing import Schedule, make_schedule
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings

_SOURCE_FIELDS = ("source", "topic", "max_range", "min_range")
_TIMING_FIELDS = ("rate", "fallback_rate", "speed")


class ReplayBridge:
    """The replay bridge service's state: the recording, its schedule, and how far it has played."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.out = node.publisher(SCAN)
        self.recording: Recording | None = None
        self.schedule: Schedule | None = None
        self.index = 0
        """The next scan of the schedule to publish."""
        self.published = 0
        """Scans published since start (the seq of the next one)."""
        self.started = 0.0
        """When the current schedule started (monotonic s)."""
        self.done = False
        """The recording has ended (and does not loop)."""
        self.stamp_base = 0.0
        """Data-clock stamp of the current schedule's start, s."""
        self.last_stamp = 0.0
        """Stamp of the last scan published, s (the data clock never goes back)."""
        self.timer: Any = None
        """The publishing timer (set by ``build``), aimed at the next scan that is due."""
        self.load(node.params)

    def load(self, p: ReplayParams) -> None:
        self.recording = None
        if not p.source:
            self.node.log("no source: set replay_bridge.source to a .bag, ROS 2 bag, CARMEN .log[.gz] or .json scan")
            return
        try:
            self.recording = read(p.source, p.topic, max_range=p.max_range, min_range=p.min_range)
        except RecordingError as exc:
            self.node.reject(str(exc))
            return
        r = self.recording
        self.node.log(r.description)
        if r.skipped:
            self.node.log(f"left out: {r.skipped}")
        self.retime(p)

    def retime(self, p: ReplayParams) -> None:
        if self.recording is None:
            return
        r = self.recording
        self.schedule = make_schedule(r.stamps, r.stamps_ok, p.rate, p.fallback_rate)
        if self.schedule.fixed_rate is not None:
            why = "as asked" if p.rate > 0 else f"recorded stamps unusable: {r.stamps_reason}"
            self.node.log(f"fixed rate {self.schedule.fixed_rate:g} Hz ({why})")
        self.index, self.done = 0, False
        self.started = time.monotonic()
        # The data clock never goes back: a new schedule starts one gap after the last stamp sent.
        self.stamp_base = self.last_stamp + 1.0 / p.fallback_rate if self.published else 0.0

    def on_timer(self) -> None:
        """The publishing timer."""
        self.tick(self.timer)

    def on_params(self, old: ReplayParams, new: ReplayParams) -> None:
        if any(getattr(old, f) != getattr(new, f) for f in _SOURCE_FIELDS):
            self.load(new)
        elif any(getattr(old, f) != getattr(new, f) for f in _TIMING_FIELDS):
            # keep the data clock growing: restart the schedule after the last stamp sent
            self.retime(new)
        self.timer.due = time.monotonic()

    def tick(self, timer) -> None:
        """Publish every scan that is due; then aim the timer at the next one."""
        if self.recording is None or self.done:
            timer.due = time.monotonic() + 0.2
            return
        p: ReplayParams = self.node.params
        s, n = self.schedule, len(self.recording.scans)
        now = time.monotonic()
        while (now - self.started) * p.speed >= s.stamp(self.index):
            if self.index >= n and not p.loop:
                self.done = True
                self.node.log(f"end of recording after {self.index} scans")
                return
            scan = self.recording.scans[self.index % n]
            self.last_stamp = self.stamp_base + s.stamp(self.index)
            self.out.put(scan.model_copy(update={"stamp": self.last_stamp, "seq": self.published}))
            self.published += 1
            self.index += 1
        timer.due = self.started + s.stamp(self.index) / p.speed


def build(settings: ZenohSettings, params: ReplayParams | None = None) -> Node:
    node = Node("replay_bridge", settings, params or ReplayParams())
    bridge = ReplayBridge(node)
    bridge.timer = node.every(0.2, bridge.on_timer)
    node.on_params = bridge.on_params
    node.shell = bridge
    return node
