"""``wallfollow replay``: play a recording back into running services.

By default only the sources are replayed (``scan`` and ``sim/truth``): perception, controller and
safety then recompute everything else live. ``topics=None`` replays every recorded topic (to watch a
recording on the dashboard with no services running).

Pacing: ``speed`` > 0 keeps the recorded gaps divided by ``speed``; ``speed == 0`` goes as fast as
the services go: after each scan it waits for the controller's or safety's command answering that
scan's seq (or ``answer_timeout``), like the simulator's lockstep clock.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import zenoh

from schemas.codec import DecodeError, decode
from schemas.messages import DriveCommand, LaserScan
from schemas.topics import DRIVE_AUTONOMY, DRIVE_SAFETY, ROOT, SCAN, TRUTH
from services.recorder import channels
from services.recorder.mcap_file import read_samples, summary
from services.runtime.client import StackClient
from services.runtime.zenoh_config import ZenohSettings

SOURCES = frozenset({SCAN.name, TRUTH.name})
REAL_CAR_BRIDGES = ("car_bridge",)
"""Services that drive a real car: while one is alive, no recording's drive commands are replayed."""


class ReplayRefused(RuntimeError):
    """Replaying these topics into this stack is not allowed (drive topics; a real car)."""


def drive_topic(path: str) -> bool:
    """A recorded topic that commands the car (drive/out, drive/teleop, drive/estop, ...)."""
    return path == "drive" or path.startswith("drive/")
BLOCK = zenoh.CongestionControl.BLOCK
"""A replay must deliver every sample: zenoh's default (drop after ~1 ms of a full queue) loses
bursts when the CPU is busy."""


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    answered: int = 0
    unanswered: int = 0


def remap(key: str, car: str) -> str:
    split = channels.split_key(key)
    return f"{ROOT}/{car}/{split[1]}" if split else key


def replay(settings: ZenohSettings, path: str, speed: float = 1.0, topics: set[str] | None = SOURCES,
           answer_timeout: float = 0.5, stop: threading.Event | None = None, match_timeout: float = 2.0,
           allow_drive: bool = False) -> ReplayStats:
    """Publish a recording's samples of ``topics`` (None: every recorded topic) into the stack.

    Drive commands in the recording (any ``drive/*`` topic among those replayed) are refused with
    ``ReplayRefused`` unless ``allow_drive``, and refused even then while a real car's bridge holds
    its liveliness token: a replayed ``drive/out`` would move the car."""
    if speed < 0:
        raise ValueError(f"speed must be >= 0 (0: as fast as the services go), got {speed}")
    stop = stop or threading.Event()
    stats = ReplayStats()
    answered_seq = {"seq": -1}
    answer = threading.Condition()

    def on_answer(sample: zenoh.Sample) -> None:
        try:
            cmd = decode(sample.payload.to_bytes(), DriveCommand)
        except DecodeError:
            return
        with answer:
            answered_seq["seq"] = max(answered_seq["seq"], cmd.seq)
            answer.notify_all()

    with StackClient(settings) as client, open(path, "rb") as f:
        pubs: dict[str, zenoh.Publisher] = {}
        subs = []  # held so they live until the session closes
        if speed == 0:
            for topic in (DRIVE_AUTONOMY, DRIVE_SAFETY):
                subs.append(client.session.declare_subscriber(topic.key(client.car), on_answer))
        # Declare every publisher first and give routing a moment to match the services'
        # subscribers, so the first samples are not published into the void.
        f.seek(0)
        chosen = [key for key in summary(f) if (split := channels.split_key(key)) is not None and (topics is None or split[1] in topics)]
        drives = sorted({channels.split_key(key)[1] for key in chosen if drive_topic(channels.split_key(key)[1])})
        if drives:
            if not allow_drive:
                raise ReplayRefused(f"the recording has drive commands ({', '.join(drives)}): replaying them into a live stack "
                                    "moves the car; pass --allow-drive to do it anyway, or leave them out with --topics")
            cars = sorted(set(REAL_CAR_BRIDGES) & set(client.alive()))
            if cars:
                raise ReplayRefused(f"a real car is connected ({', '.join(cars)} is alive for car {client.car}): "
                                    f"drive commands ({', '.join(drives)}) are never replayed into it")
        for key in chosen:
            pubs[remap(key, client.car)] = client.session.declare_publisher(remap(key, client.car), express=True, congestion_control=BLOCK)
        f.seek(0)
        deadline = time.monotonic() + match_timeout
        while pubs and time.monotonic() < deadline and not all(p.matching_status.matching for p in pubs.values()):
            time.sleep(0.02)
        start_wall = time.monotonic()
        first_log: int | None = None
        for sample in read_samples(f, set(topics) if topics is not None else None):
            if stop.is_set():
                break
            key = remap(sample.key, client.car)
            if first_log is None:
                first_log = sample.log_time_ns
            if speed > 0:
                due = start_wall + (sample.log_time_ns - first_log) / 1e9 / speed
                delay = due - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            if key not in pubs:
                pubs[key] = client.session.declare_publisher(key, express=True, congestion_control=BLOCK)
            pubs[key].put(sample.payload)
            name = channels.split_key(key)[1] if channels.split_key(key) else key
            stats.published[name] = stats.published.get(name, 0) + 1
            if speed == 0 and name == SCAN.name:
                try:
                    seq = decode(sample.payload, LaserScan).seq
                except DecodeError:
                    continue
                deadline = time.monotonic() + answer_timeout
                with answer:
                    while answered_seq["seq"] < seq and not stop.is_set():
                        left = deadline - time.monotonic()
                        if left <= 0:
                            break
                        answer.wait(left)
                    if answered_seq["seq"] >= seq:
                        stats.answered += 1
                    else:
                        stats.unanswered += 1
        stats.seconds = time.monotonic() - start_wall
    return stats
