"""Real 2D laser recordings as our LaserScans: ROS 1/2 bags, CARMEN logs, single-scan JSON files.

Each reader returns a :class:`Recording` (scans in order, with their recorded stamps) and says
whether those stamps can pace a replay. Their quirks, from shared/data/real_scans/SOURCES.txt:

* CARMEN ``FLASER n r1..rn x y theta odom_x odom_y odom_theta timestamp host logger_timestamp``:
  angles are not stored; 180 beams span -pi/2..pi/2 (``linspace``, step pi/(n-1)). The largest
  value is a no-return code (81.83, 50.00, 51.16 m): readings above ``max_range`` become +inf.
  Unknown line types (ODOM, NEFF, PARAM, comments) are skipped. The infinite-corridor log's stamps
  are broken (negative, then a uint32 wrap); the corrected intel/aces logs are subsampled (scans
  seconds apart): neither paces a live-rate replay, so a fixed rate is used.
* Bags (rosbags AnyReader): any topic of type sensor_msgs/LaserScan can be remapped onto our scan.
  Hokuyo error codes below range_min (0.006-0.02 m in negative_2.bag) become NaN (REP 117: error).
* laser_line_extraction JSON: ``{"ranges": [...], "bearings": [...]}``, 0 = no return (+inf),
  values below 0.02 m are error codes (NaN); no stamps.
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from schemas.messages import LaserScan

LIVE_RATE_MAX_GAP_S = 1.0
"""Recorded stamps further apart than this (median) are not a live-rate stream."""


class SourceError(ValueError):
    """A recording that cannot be played; the text says why."""


@dataclass
class Recording:
    scans: list[LaserScan]
    """Stamps as recorded (possibly broken); the replay restamps on its own clock."""
    description: str
    stamps_ok: bool
    stamps_reason: str = ""
    skipped: dict[str, int] = field(default_factory=dict)
    """Lines or messages left out, by reason."""
    topic: str = ""
    """Bags: the LaserScan topic played."""

    @property
    def stamps(self) -> np.ndarray:
        return np.array([s.stamp for s in self.scans], dtype=np.float64)


def stamps_usable(stamps: np.ndarray) -> tuple[bool, str]:
    """Can these stamps pace a replay? (ok, reason if not)."""
    if stamps.size < 2:
        return False, "fewer than two scans"
    if not np.isfinite(stamps).all() or (stamps < 0).any():
        return False, "negative or non-finite stamps"
    gaps = np.diff(stamps)
    if (gaps <= 0).any():
        return False, f"{int((gaps <= 0).sum())} stamps do not increase"
    median = float(np.median(gaps))
    if median > LIVE_RATE_MAX_GAP_S:
        return False, f"median gap {median:.2f} s: a subsampled log, not a live-rate stream"
    return True, ""


def clean_ranges(ranges: np.ndarray, error_below: float, no_return_above: float, zero_is_no_return: bool = True) -> np.ndarray:
    """REP 117: readings above ``no_return_above`` -> +inf (no return), readings below
    ``error_below`` -> NaN (error codes); exact zeros -> +inf where the format says 0 is "no
    return" (CARMEN, the JSON scans), NaN otherwise (Hokuyo-style bag drivers)."""
    r = np.array(ranges, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        zero = r == 0.0
        r[r > no_return_above] = np.inf
        r[r < error_below] = np.nan
        if zero_is_no_return:
            r[zero] = np.inf
        else:
            r[zero] = np.nan
    return r


# --- CARMEN ----------------------------------------------------------------------------------


def read_carmen(path: str | Path, max_range: float = 40.0, min_range: float = 0.0) -> Recording:
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    scans: list[LaserScan] = []
    skipped: dict[str, int] = {}
    try:
        with opener(path, "rt", encoding="utf-8", errors="replace") as f:
            for lineno, line in enumerate(f, 1):
                parts = line.split()
                if not parts or parts[0] != "FLASER":
                    kind = parts[0] if parts else "empty"
                    skipped[kind] = skipped.get(kind, 0) + 1
                    continue
                try:
                    n = int(parts[1])
                    if n < 2 or len(parts) != n + 11:
                        raise ValueError(f"{len(parts)} fields for {n} beams (expected {n + 11})")
                    ranges = np.array(parts[2 : 2 + n], dtype=np.float64)
                    stamp = float(parts[2 + n + 6])
                except (ValueError, IndexError) as exc:
                    skipped["bad FLASER"] = skipped.get("bad FLASER", 0) + 1
                    if skipped["bad FLASER"] == 1:
                        skipped[f"first bad FLASER at line {lineno}: {exc}"] = 1
                    continue
                scans.append(LaserScan(
                    stamp=stamp if math.isfinite(stamp) else 0.0, frame_id="laser", seq=len(scans),
                    angle_min=-math.pi / 2, angle_max=math.pi / 2, angle_increment=math.pi / (n - 1),
                    range_min=min_range, range_max=max_range,
                    ranges=clean_ranges(ranges, min_range, max_range),
                ))
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise SourceError(f"{path}: cannot read the CARMEN log: {exc}") from None
    if not scans:
        raise SourceError(f"{path}: no FLASER lines (found: {', '.join(f'{k} x{v}' for k, v in skipped.items()) or 'nothing'})")
    ok, reason = stamps_usable(np.array([s.stamp for s in scans]))
    return Recording(scans, f"CARMEN log {path.name}: {len(scans)} scans of {scans[0].ranges.size} beams", ok, reason, skipped)


# --- ROS bags --------------------------------------------------------------------------------


def read_bag(path: str | Path, topic: str = "", min_range: float = 0.0, max_range: float = 40.0) -> Recording:
    """A ROS 1 .bag or a ROS 2 bag (folder, .db3 or .mcap); ``topic`` picks the LaserScan topic."""
    from rosbags.highlevel import AnyReader

    from services.car_bridge.ros_msgs import ros_scan_to_schema

    path = Path(path)
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:
        raise SourceError(f"{path}: not a readable ROS bag: {exc}") from None
    try:
        scan_topics = sorted({c.topic for c in reader.connections if c.msgtype == "sensor_msgs/msg/LaserScan"})
        if not scan_topics:
            raise SourceError(f"{path}: no sensor_msgs/LaserScan topic (topics: {', '.join(sorted({c.topic for c in reader.connections}))})")
        chosen = topic or scan_topics[0]
        if chosen not in scan_topics:
            raise SourceError(f"{path}: no LaserScan topic {chosen!r}; remap one of: {', '.join(scan_topics)}")
        scans: list[LaserScan] = []
        skipped: dict[str, int] = {}
        for conn, _t, raw in reader.messages(connections=[c for c in reader.connections if c.topic == chosen]):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
                scan = ros_scan_to_schema(msg, seq=len(scans))
            except Exception as exc:  # RosDecodeError or a rosbags error: count it and go on
                key = f"{type(exc).__name__}: {exc}"[:120]
                skipped[key] = skipped.get(key, 0) + 1
                continue
            error_below = max(min_range, scan.range_min)
            scan = scan.model_copy(update={"ranges": clean_ranges(scan.ranges, error_below, min(max_range, scan.range_max), zero_is_no_return=False)})
            scans.append(scan)
    finally:
        reader.close()
    if not scans:
        raise SourceError(f"{path}: no usable scans on {chosen} ({skipped})")
    ok, reason = stamps_usable(np.array([s.stamp for s in scans]))
    return Recording(scans, f"bag {path.name} {chosen}: {len(scans)} scans of {scans[0].ranges.size} beams", ok, reason, skipped, chosen)


# --- laser_line_extraction JSON ------------------------------------------------------------


def read_json_scan(path: str | Path, min_range: float = 0.02, max_range: float = 40.0) -> Recording:
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        ranges = np.asarray(doc["ranges"], dtype=np.float64)
        bearings = np.asarray(doc["bearings"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SourceError(f"{path}: not a {{ranges, bearings}} JSON scan: {exc}") from None
    if ranges.ndim != 1 or ranges.size < 2 or ranges.shape != bearings.shape:
        raise SourceError(f"{path}: {ranges.size} ranges for {bearings.size} bearings")
    step = float(np.mean(np.diff(bearings)))
    if step == 0.0 or not np.allclose(np.diff(bearings), step, atol=1e-4):
        raise SourceError(f"{path}: bearings are not evenly spaced")
    scan = LaserScan(
        stamp=0.0, frame_id="laser", angle_min=float(bearings[0]), angle_max=float(bearings[-1]), angle_increment=step,
        range_min=max(min_range, 0.02), range_max=max_range, ranges=clean_ranges(ranges, max(min_range, 0.02), max_range),
    )
    return Recording([scan], f"JSON scan {path.name}: {ranges.size} beams", False, "a single scan has no timing")


def load(path: str | Path, topic: str = "", max_range: float = 40.0, min_range: float = 0.0) -> Recording:
    p = Path(path)
    name = p.name.lower()
    if not p.exists():
        raise SourceError(f"{path}: no such file or folder")
    if name.endswith((".log", ".log.gz", ".clf", ".clf.gz")):
        return read_carmen(p, max_range=max_range, min_range=min_range)
    if name.endswith(".json"):
        return read_json_scan(p, min_range=min_range or 0.02, max_range=max_range)
    if name.endswith((".bag", ".db3", ".mcap")) or p.is_dir():
        return read_bag(p, topic, min_range=min_range, max_range=max_range)
    raise SourceError(f"{path}: unknown recording type (expected .bag, a ROS 2 bag, .mcap, .db3, .log[.gz] or .json)")
