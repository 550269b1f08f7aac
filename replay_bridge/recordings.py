"""Real 2D laser recordings as our LaserScans: ROS 1/2 bags, CARMEN logs, single-scan JSON files.

One reader for both users: the replay bridge (one stream onto the scan topic, paced by the recorded
stamps where they can pace it) and perception's real-data tests and benchmark (every laser of a
recording, with the CARMEN poses).

Readings come out in REP 117 form, whatever the format wrote (perception, the dashboard and the
replay see real data exactly as they see the simulator's):

* ``+inf``: no return. The format's no-return code (CARMEN values above ``max_range``, exact zeros
  in CARMEN and JSON) and, in bags, readings above the message's range_max (or ``max_range``).
* ``NaN``: measurement error. Readings below ``min_range`` (error codes: below the format's or the
  message's range_min) and, in bags, exact zeros (Hokuyo-style drivers write 0 for an error).
* anything else is the recorded range. range_min / range_max are the format's (JSON 0.02 m, CARMEN
  0..``max_range``) or the message's; ``LaserScan.valid_mask`` and perception drop NaN and inf.

Each reader returns :class:`Recording` (scans in order with their recorded stamps, possibly broken)
and says whether those stamps can pace a replay (:func:`stamps_usable`: strictly increasing, not
negative, at a live rate). :func:`restamp_unusable` replaces unusable stamps by a fixed rate.
Which of a bag's streams: :func:`read` gives one (the ``topic`` asked for, else the first LaserScan
topic by name), :func:`read_all` every LaserScan topic as its own Recording. Files that cannot be
read raise :class:`RecordingError`, naming the file and why.

Format quirks, from shared/data/real_scans/SOURCES.txt:

* CARMEN logs (``.log``, ``.clf``, optionally ``.gz``), ``FLASER n r1..rn x y theta odom_x odom_y
  odom_theta timestamp host logger_timestamp``: only FLASER lines are scans; unknown line types
  (ODOM, NEFF, PARAM, comments) are counted in ``skipped`` and left out, as are FLASER lines
  without exactly n + 11 fields. Angles are not stored: 180 degrees, angle_min = -pi/2 and
  increment = pi / (n - 1) (``linspace``, ple's carmenread.m). The largest value is a no-return
  code (81.83, 50.00, 51.16 m): readings above ``max_range`` (40 m) become +inf. The corrected
  pose (x, y, theta) of each scan is kept in ``poses``. The infinite-corridor log's stamps are
  broken (negative, then a uint32 wrap); the corrected intel/aces logs are subsampled (scans
  seconds apart, intel also has backward steps): none of them paces a live-rate replay.
* ROS 1 / ROS 2 bags (folder, ``.bag``, ``.db3``, ``.mcap``) via rosbags AnyReader: any topic of
  type sensor_msgs/LaserScan can be remapped onto our scan; the leg_tracker bag has /left_scan,
  /rear_scan and /right_scan and no /scan. Hokuyo error codes below range_min (0.006-0.02 m in
  negative_2.bag) become NaN. Messages that break our LaserScan contract are counted in ``skipped``.
* laser_line_extraction JSON: ``{"ranges": [...], "bearings": [...]}`` with uniform bearings;
  0 = no return (+inf), values below 0.02 m are error codes (NaN, range_min = 0.02); no stamps.
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterator

import numpy as np

from schemas.messages import LaserScan

LIVE_RATE_MAX_GAP_S = 1.0
"""Recorded stamps further apart than this (median) are not a live-rate stream."""
CARMEN_NO_RETURN_M = 40.0
"""CARMEN readings above this are the logger's no-return code, not ranges."""
JSON_RANGE_MIN_M = 0.02
"""laser_line_extraction scans: readings below this are error codes."""
LASERSCAN_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/LaserScan")

CARMEN_SUFFIXES = (".log", ".log.gz", ".clf", ".clf.gz")
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
RECORDING_PATTERNS = ("*.json", "*.log", "*.log.gz", "*.bag")
"""What :func:`find` lists in a directory."""


class RecordingError(ValueError):
    """A file that cannot be read as a recording; the text says which file and why."""


@dataclass
class Recording:
    """One laser's scans in a recording, in order."""

    name: str
    """File name, plus the topic for a bag stream (``negative_2.bag/left_scan``)."""
    scans: list[LaserScan]
    """Stamps as recorded (possibly broken) unless :func:`restamp_unusable` replaced them."""
    description: str
    stamps_ok: bool
    """Can the stamps pace a replay (:func:`stamps_usable`)?"""
    stamps_reason: str = ""
    topic: str = ""
    """Bags: the LaserScan topic."""
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    """Map-frame pose (x, y, theta) of each scan where the recording has one (CARMEN corrected logs)."""
    skipped: dict[str, int] = field(default_factory=dict)
    """Lines or messages left out, by reason."""
    notes: list[str] = field(default_factory=list)
    """What the reader assumed or changed, for reports."""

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


def restamp_unusable(recording: Recording, rate_hz: float) -> Recording:
    """The recording itself where its stamps are usable; else a copy with scans 1/rate_hz apart from 0."""
    if recording.stamps_ok:
        return recording
    if rate_hz <= 0:
        raise ValueError(f"rate_hz must be positive, not {rate_hz}")
    scans = [s.model_copy(update={"stamp": i / rate_hz}) for i, s in enumerate(recording.scans)]
    note = f"recorded timestamps unusable ({recording.stamps_reason}); replaced by {rate_hz:g} Hz"
    ok, reason = stamps_usable(np.arange(len(scans)) / rate_hz)
    return replace(recording, scans=scans, stamps_ok=ok, stamps_reason=reason, notes=[*recording.notes, note])


def clean_ranges(ranges: np.ndarray, error_below: float, no_return_above: float, zero_is_no_return: bool = True) -> np.ndarray:
    """REP 117 (float32): readings above ``no_return_above`` -> +inf (no return), readings below
    ``error_below`` -> NaN (error codes); exact zeros -> +inf where the format says 0 is "no
    return" (CARMEN, the JSON scans), NaN otherwise (Hokuyo-style bag drivers)."""
    r = np.array(ranges, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        zero = r == 0.0
        r[r > no_return_above] = np.inf
        r[r < error_below] = np.nan
        r[zero] = np.inf if zero_is_no_return else np.nan
    return r


# --- CARMEN ----------------------------------------------------------------------------------


def read_carmen(path: str | Path, max_range: float = CARMEN_NO_RETURN_M, min_range: float = 0.0) -> Recording:
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    scans: list[LaserScan] = []
    poses: list[tuple[float, float, float]] = []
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
                    x, y, theta = (float(v) for v in parts[2 + n : 5 + n])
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
                poses.append((x, y, theta))
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise RecordingError(f"{path}: cannot read the CARMEN log: {exc}") from None
    if not scans:
        raise RecordingError(f"{path}: no FLASER lines (found: {', '.join(f'{k} x{v}' for k, v in skipped.items()) or 'nothing'})")
    ok, reason = stamps_usable(np.array([s.stamp for s in scans]))
    notes = [f"{len(scans)} FLASER scans; angles assumed -90..+90 deg; readings > {max_range:g} m are no-return codes (+inf)"]
    if skipped.get("bad FLASER"):
        notes.append(f"{skipped['bad FLASER']} malformed FLASER lines skipped")
    if not ok:
        notes.append(f"recorded stamps cannot pace a replay: {reason}")
    return Recording(path.name, scans, f"CARMEN log {path.name}: {len(scans)} scans of {scans[0].ranges.size} beams",
                     ok, reason, poses=poses, skipped=skipped, notes=notes)


# --- ROS bags --------------------------------------------------------------------------------


def read_bag(path: str | Path, topic: str = "", *, all_topics: bool = False, min_range: float = 0.0,
             max_range: float = CARMEN_NO_RETURN_M) -> list[Recording]:
    """A ROS 1 .bag or a ROS 2 bag (folder, .db3 or .mcap): one Recording per LaserScan topic read.

    ``all_topics``: every sensor_msgs/LaserScan topic, sorted by name. Otherwise only ``topic``
    (a remap: any LaserScan topic), or the first LaserScan topic by name where it is empty."""
    from rosbags.highlevel import AnyReader  # a runtime dependency already (car bridge); imported lazily

    from car_bridge.ros_msgs import ros_scan_to_schema

    path = Path(path)
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:  # rosbags raises its own types for truncated or foreign files
        raise RecordingError(f"{path}: not a readable ROS bag: {exc}") from None
    try:
        scan_topics = sorted({c.topic for c in reader.connections if c.msgtype in LASERSCAN_TYPES})
        if not scan_topics:
            raise RecordingError(f"{path}: no sensor_msgs/LaserScan topic (topics: {', '.join(sorted({c.topic for c in reader.connections}))})")
        if all_topics:
            chosen = scan_topics
        elif (topic or scan_topics[0]) in scan_topics:
            chosen = [topic or scan_topics[0]]
        else:
            raise RecordingError(f"{path}: no LaserScan topic {topic!r}; remap one of: {', '.join(scan_topics)}")
        scans: dict[str, list[LaserScan]] = {t: [] for t in chosen}
        skipped: dict[str, dict[str, int]] = {t: {} for t in chosen}
        try:
            for conn, _t, raw in reader.messages(connections=[c for c in reader.connections if c.topic in scans]):
                out = scans[conn.topic]
                try:
                    scan = ros_scan_to_schema(reader.deserialize(raw, conn.msgtype), seq=len(out))
                except Exception as exc:  # RosDecodeError or a rosbags error: count it and go on
                    key = f"{type(exc).__name__}: {exc}"[:120]
                    skipped[conn.topic][key] = skipped[conn.topic].get(key, 0) + 1
                    continue
                ranges = clean_ranges(scan.ranges, max(min_range, scan.range_min), min(max_range, scan.range_max), zero_is_no_return=False)
                out.append(scan.model_copy(update={"ranges": ranges, "frame_id": scan.frame_id or "laser"}))
        except Exception as exc:
            raise RecordingError(f"{path}: not a readable ROS bag: {exc}") from None
    finally:
        reader.close()
    recordings = []
    for t in chosen:
        if not scans[t]:
            raise RecordingError(f"{path}: no usable scans on {t} ({skipped[t]})")
        ok, reason = stamps_usable(np.array([s.stamp for s in scans[t]]))
        first = scans[t][0]
        recordings.append(Recording(
            f"{path.name}{t}", scans[t], f"bag {path.name} {t}: {len(scans[t])} scans of {first.ranges.size} beams", ok, reason,
            topic=t, skipped=skipped[t],
            notes=[f"{len(scans[t])} scans; readings below range_min {max(min_range, first.range_min):g} m are error codes (NaN)"]
            + ([] if ok else [f"recorded stamps cannot pace a replay: {reason}"]),
        ))
    return recordings


# --- laser_line_extraction JSON ------------------------------------------------------------


def read_json(path: str | Path, min_range: float = JSON_RANGE_MIN_M, max_range: float = CARMEN_NO_RETURN_M) -> Recording:
    """One scan; readings below max(min_range, 0.02 m) are error codes."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        ranges = np.asarray(doc["ranges"], dtype=np.float64)
        bearings = np.asarray(doc["bearings"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"{path}: not a {{ranges, bearings}} JSON scan: {exc}") from None
    if ranges.ndim != 1 or ranges.size < 2 or ranges.shape != bearings.shape:
        raise RecordingError(f"{path}: ranges and bearings must be equal-length lists of at least 2 numbers "
                             f"({ranges.size} ranges, {bearings.size} bearings)")
    steps = np.diff(bearings)
    step = float(steps.mean())
    if step == 0.0 or not np.allclose(steps, step, atol=1e-4):
        raise RecordingError(f"{path}: bearings are not evenly spaced")
    error_below = max(min_range, JSON_RANGE_MIN_M)
    scan = LaserScan(
        stamp=0.0, frame_id="laser", angle_min=float(bearings[0]), angle_max=float(bearings[-1]), angle_increment=step,
        range_min=error_below, range_max=max_range, ranges=clean_ranges(ranges, error_below, max_range),
    )
    return Recording(path.name, [scan], f"JSON scan {path.name}: {ranges.size} beams", False, "a single scan has no timing",
                     notes=[f"single scan; 0 = no return (+inf), < {error_below:g} m = error code (NaN)"])


# --- any recording -----------------------------------------------------------------------------


def read_all(path: str | Path, max_range: float = CARMEN_NO_RETURN_M, min_range: float = 0.0) -> list[Recording]:
    """Every laser stream of a recording, by its file name: one per LaserScan topic of a bag, else one."""
    return _read(Path(path), "", True, max_range, min_range)


def read(path: str | Path, topic: str = "", max_range: float = CARMEN_NO_RETURN_M, min_range: float = 0.0) -> Recording:
    """One laser stream of a recording, by its file name; for a bag the LaserScan ``topic`` (empty:
    the first by name)."""
    return _read(Path(path), topic, False, max_range, min_range)[0]


def _read(path: Path, topic: str, all_topics: bool, max_range: float, min_range: float) -> list[Recording]:
    name = path.name.lower()
    if name.endswith(".json"):
        kind = "json"
    elif name.endswith(CARMEN_SUFFIXES):
        kind = "carmen"
    elif name.endswith(BAG_SUFFIXES) or path.is_dir():
        kind = "bag"
    else:
        raise RecordingError(f"{path}: unknown recording type (expected .bag, a ROS 2 bag, .mcap, .db3, .log[.gz], .clf[.gz] or .json)")
    if not path.exists():
        raise RecordingError(f"{path}: no such file or folder")
    if kind == "bag":
        return read_bag(path, topic, all_topics=all_topics, min_range=min_range, max_range=max_range)
    if kind == "carmen":
        return [read_carmen(path, max_range=max_range, min_range=min_range)]
    return [read_json(path, min_range=min_range, max_range=max_range)]


def find(directory: str | Path) -> Iterator[Path]:
    """Recordings in a directory, sorted by name."""
    directory = Path(directory)
    seen: set[Path] = set()
    for pattern in RECORDING_PATTERNS:
        seen.update(directory.glob(pattern))
    return iter(sorted(seen))
