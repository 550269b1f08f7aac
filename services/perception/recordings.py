"""Real 2D laser recordings as LaserScan messages: ROS 1 bags, CARMEN logs and single-scan JSON files.

Each reader turns its format's quirks into plain REP 117 scans, so perception sees real data exactly
as it sees the simulator's:

- JSON (laser_line_extraction samples): ``{"ranges": [...], "bearings": [...]}`` with uniform
  bearings; 0 means no return and values below 0.02 m are error codes (range_min = 0.02).
- CARMEN logs (``.log`` or ``.log.gz``): only FLASER lines are scans (ODOM, NEFF, PARAM, comments
  and unknown types are skipped). Angles are not stored: 180 degrees, angle_min = -pi/2 and
  increment = pi / (n - 1) (ple's carmenread.m). The no-return code (50-82 m) becomes +inf
  (every reading above 40 m). The corrected pose (x, y, theta) is kept. Broken clocks (not strictly
  increasing, e.g. uint32 wrap-around) are replaced by a fixed rate.
- ROS 1 / ROS 2 bags via ``rosbags``: every sensor_msgs/LaserScan topic is one stream (the
  leg_tracker bag has /left_scan, /rear_scan and /right_scan and no /scan); readings below the
  message's range_min (Hokuyo error codes) are invalid as they are.
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from schemas.messages import LaserScan

CARMEN_NO_RETURN_M = 40.0
"""CARMEN readings above this are the logger's no-return code, not ranges."""
CARMEN_RANGE_MAX_M = 40.0
JSON_RANGE_MIN_M = 0.02
FALLBACK_RATE_HZ = 1.0
"""Stamps given to scans whose recorded clock is unusable (one scan per second)."""


class RecordingError(ValueError):
    """A file that cannot be read as a recording; the text says which file and why."""


@dataclass
class Stream:
    """One laser's scans in a recording, in time order."""

    name: str
    scans: list[LaserScan]
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    """Map-frame pose (x, y, theta) of each scan where the recording has one (CARMEN corrected logs)."""
    notes: list[str] = field(default_factory=list)


def read_json(path: Path) -> list[Stream]:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        ranges = np.asarray(data["ranges"], dtype=np.float64)
        bearings = np.asarray(data["bearings"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"{path}: not a ranges/bearings JSON scan: {exc}") from None
    if ranges.ndim != 1 or ranges.shape != bearings.shape or ranges.size < 2:
        raise RecordingError(f"{path}: ranges and bearings must be equal-length lists of at least 2 numbers")
    steps = np.diff(bearings)
    increment = float(steps.mean())
    if increment == 0 or np.abs(steps - increment).max() > 1e-4 * abs(increment) + 1e-9:
        raise RecordingError(f"{path}: bearings are not uniformly spaced")
    scan = LaserScan(
        stamp=0.0, frame_id="laser", angle_min=float(bearings[0]), angle_max=float(bearings[-1]),
        angle_increment=increment, range_min=JSON_RANGE_MIN_M, range_max=float(np.nanmax(ranges)) + 1.0,
        ranges=np.where(ranges > 0, ranges, np.inf).astype(np.float32),
    )
    return [Stream(path.name, [scan], notes=["single scan; 0 = no return, < 0.02 m = error code"])]


def _open_text(path: Path):
    return gzip.open(path, "rt", encoding="ascii", errors="replace") if path.suffix == ".gz" else open(path, encoding="ascii", errors="replace")


def read_carmen(path: Path) -> list[Stream]:
    path = Path(path)
    ranges_list: list[np.ndarray] = []
    poses: list[tuple[float, float, float]] = []
    stamps: list[float] = []
    skipped = 0
    try:
        with _open_text(path) as f:
            for line_no, line in enumerate(f, 1):
                if not line.startswith("FLASER "):
                    continue
                parts = line.split()
                try:
                    n = int(parts[1])
                    values = np.array(parts[2 : 2 + n], dtype=np.float64)
                    x, y, theta = (float(v) for v in parts[2 + n : 5 + n])
                    stamp = float(parts[8 + n])
                except (IndexError, ValueError):
                    skipped += 1
                    continue
                if n < 2 or values.size != n:
                    skipped += 1
                    continue
                ranges_list.append(values)
                poses.append((x, y, theta))
                stamps.append(stamp)
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise RecordingError(f"{path}: cannot read: {exc}") from None
    if not ranges_list:
        raise RecordingError(f"{path}: no FLASER lines")
    notes = [f"{len(ranges_list)} FLASER scans; angles assumed -90..+90 deg; readings > {CARMEN_NO_RETURN_M:g} m are no-return codes"]
    if skipped:
        notes.append(f"{skipped} malformed FLASER lines skipped")
    times = np.asarray(stamps)
    if times.size > 1 and not (np.all(np.diff(times) > 0) and np.all(times >= 0) and times.max() < 1e9):
        notes.append(f"recorded timestamps unusable (not increasing or wrapped); replaced by {FALLBACK_RATE_HZ:g} Hz")
        times = np.arange(times.size) / FALLBACK_RATE_HZ
    scans = []
    for seq, (values, stamp) in enumerate(zip(ranges_list, times.tolist())):
        n = values.size
        r = np.where(values > CARMEN_NO_RETURN_M, np.inf, values)
        scans.append(LaserScan(
            stamp=stamp, seq=seq, frame_id="laser", angle_min=-math.pi / 2, angle_max=math.pi / 2,
            angle_increment=math.pi / (n - 1), range_min=0.0, range_max=CARMEN_RANGE_MAX_M, ranges=r.astype(np.float32),
        ))
    return [Stream(path.name, scans, poses, notes)]


def read_bag(path: Path, topics: list[str] | None = None) -> list[Stream]:
    """Every sensor_msgs/LaserScan topic of a ROS 1 or ROS 2 bag (or only ``topics``)."""
    from rosbags.highlevel import AnyReader  # a runtime dependency already (car bridge); imported lazily

    path = Path(path)
    streams: dict[str, Stream] = {}
    try:
        with AnyReader([path]) as reader:
            connections = [c for c in reader.connections if c.msgtype in ("sensor_msgs/msg/LaserScan", "sensor_msgs/LaserScan")
                           and (topics is None or c.topic in topics)]
            if not connections:
                raise RecordingError(f"{path}: no sensor_msgs/LaserScan topic" + (f" among {topics}" if topics else ""))
            for connection, _, raw in reader.messages(connections=connections):
                m = reader.deserialize(raw, connection.msgtype)
                stream = streams.setdefault(connection.topic, Stream(f"{path.name}{connection.topic}", []))
                stream.scans.append(LaserScan(
                    stamp=m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, seq=len(stream.scans),
                    frame_id=m.header.frame_id or "laser", angle_min=m.angle_min, angle_max=m.angle_max,
                    angle_increment=m.angle_increment, time_increment=m.time_increment, scan_time=m.scan_time,
                    range_min=m.range_min, range_max=m.range_max, ranges=np.asarray(m.ranges, dtype=np.float32),
                ))
    except RecordingError:
        raise
    except Exception as exc:  # rosbags raises its own types for truncated or foreign files
        raise RecordingError(f"{path}: not a readable bag: {exc}") from None
    for s in streams.values():
        s.notes.append(f"{len(s.scans)} scans; readings below range_min are error codes")
    return list(streams.values())


def read(path: Path | str) -> list[Stream]:
    """Read any supported recording by its file name."""
    path = Path(path)
    name = path.name
    if name.endswith(".json"):
        return read_json(path)
    if name.endswith(".log") or name.endswith(".log.gz"):
        return read_carmen(path)
    if name.endswith(".bag") or name.endswith(".mcap") or name.endswith(".db3") or path.is_dir():
        return read_bag(path)
    raise RecordingError(f"{path}: unknown recording type (expected .json, .log[.gz] or a bag)")


RECORDING_PATTERNS = ("*.json", "*.log", "*.log.gz", "*.bag")


def find(directory: Path | str) -> Iterator[Path]:
    """Recordings in a directory, sorted by name."""
    directory = Path(directory)
    seen: set[Path] = set()
    for pattern in RECORDING_PATTERNS:
        seen.update(directory.glob(pattern))
    return iter(sorted(seen))
