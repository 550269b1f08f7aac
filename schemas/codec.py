"""Binary wire codec: a 4-byte header (magic, schema version, kind) and a body.

Hot-path messages (scans, walls, drive commands) use fixed little-endian struct layouts with raw
float32 arrays; the rest are pydantic JSON. Decoding checks every length and value it relies on and
raises :class:`DecodeError` naming what is wrong, so services can reject, count and carry on.
"""

from __future__ import annotations

import json
import math
import struct
from typing import Callable, TypeVar

import numpy as np
from pydantic import BaseModel, ValidationError

from schemas.messages import (
    ControllerState,
    DriveCommand,
    FollowedWall,
    GroundTruth,
    LaserScan,
    LogLine,
    MuxStatus,
    Odometry,
    ParamReply,
    RecoveryState,
    SafetyStatus,
    ServiceHealth,
    SceneEvent,
    Walls,
    WallScene,
    WallSegment,
    drive_problem,
    ranges_problem,
    scan_problem,
    stamp_problem,
    trusted,
)
from schemas.validation import format_validation_error

SCHEMA_VERSION = 1
MAGIC = b"WF"
_HEADER = struct.Struct("<2sBB")
MAX_BEAMS = 100_000
MAX_SEGMENTS = 10_000

M = TypeVar("M", bound=BaseModel)


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type; the text says why."""


def _check_finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise DecodeError(f"{name} is {v}, must be finite")


def _read_str(payload: memoryview, offset: int, what: str) -> tuple[str, int]:
    if offset + 2 > len(payload):
        raise DecodeError(f"truncated before the length of {what}")
    (n,) = struct.unpack_from("<H", payload, offset)
    offset += 2
    if offset + n > len(payload):
        raise DecodeError(f"{what}: length says {n} bytes, only {len(payload) - offset} left")
    try:
        text = bytes(payload[offset : offset + n]).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DecodeError(f"{what} is not UTF-8: {exc}") from None
    return text, offset + n


def _pack_str(text: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) > 0xFFFF:
        raise ValueError("string too long for the wire format")
    return struct.pack("<H", len(raw)) + raw


def _unpack(fmt: struct.Struct, payload: memoryview, offset: int, what: str) -> tuple:
    if offset + fmt.size > len(payload):
        raise DecodeError(f"{what}: truncated, need {fmt.size} bytes at offset {offset}, have {len(payload) - offset}")
    return fmt.unpack_from(payload, offset)


# --- LaserScan -------------------------------------------------------------------------------

_SCAN = struct.Struct("<dQdddffffII")


def _encode_scan(m: LaserScan) -> bytes:
    ranges = np.ascontiguousarray(m.ranges, dtype="<f4")
    intensities = np.ascontiguousarray(m.intensities, dtype="<f4")
    head = _SCAN.pack(
        m.stamp, m.seq, m.angle_min, m.angle_max, m.angle_increment, m.time_increment,
        m.scan_time, m.range_min, m.range_max, ranges.size, intensities.size,
    )
    return b"".join((head, _pack_str(m.frame_id), ranges.tobytes(), intensities.tobytes()))


def _decode_scan(payload: memoryview, offset: int) -> LaserScan:
    (stamp, seq, a_min, a_max, a_inc, t_inc, scan_time, r_min, r_max, n, n_int) = _unpack(_SCAN, payload, offset, "LaserScan header")
    offset += _SCAN.size
    problem = stamp_problem(stamp) or scan_problem(n, a_min, a_max, a_inc, r_min, r_max, t_inc, scan_time)
    if problem:
        raise DecodeError(problem)
    if n > MAX_BEAMS or n_int > MAX_BEAMS:
        raise DecodeError(f"{n} ranges / {n_int} intensities exceed the limit of {MAX_BEAMS}")
    if n_int not in (0, n):
        raise DecodeError(f"intensities has {n_int} values for {n} ranges")
    frame_id, offset = _read_str(payload, offset, "frame_id")
    need = 4 * (n + n_int)
    have = len(payload) - offset
    if have != need:
        raise DecodeError(f"ranges: header says {n} + {n_int} float32 values ({need} bytes), payload holds {have} bytes")
    ranges = np.frombuffer(payload, dtype="<f4", count=n, offset=offset).astype(np.float32)
    intensities = np.frombuffer(payload, dtype="<f4", count=n_int, offset=offset + 4 * n).astype(np.float32)
    if np.isnan(intensities).any():
        raise DecodeError("intensities contain NaN")
    problem = ranges_problem(ranges)
    if problem:
        raise DecodeError(problem)
    # Ranges may hold +inf / -inf / NaN: REP 117 invalid readings are data, not errors.
    return trusted(LaserScan,
        stamp=stamp, frame_id=frame_id, seq=seq, angle_min=a_min, angle_max=a_max,
        angle_increment=a_inc, time_increment=t_inc, scan_time=scan_time, range_min=r_min,
        range_max=r_max, ranges=ranges, intensities=intensities,
    )


# --- Walls -----------------------------------------------------------------------------------

_WALLS = struct.Struct("<dQdB")
"""stamp, seq, front_distance, flags: bit 0 left, bit 1 right wall, bits 2-3 see _RETIRED, bit 4
blind, bit 5 left, bit 6 right scene."""
_FOLLOWED = struct.Struct("<ddi")
_RETIRED = ((4, struct.Struct("<dddB"), "corner"), (8, struct.Struct("<dd"), "wall_end"))
"""Flags bits 2 and 3: Walls.corner (x, y, angle, kind) and Walls.wall_end (x, y), perception's
old detector beside the wall scene, which decided nothing the car did. They are no longer
written; payloads from before (recordings) still carry them, and the decoder reads past them.
The layout is unchanged otherwise, so no new schema version: older decoders read new payloads
(the bits are clear) and this one reads old payloads (without those two fields)."""
_SEGMENT_FIELDS = ("x0", "y0", "x1", "y1", "r", "theta", "n_points", "residual")
_SEGMENT = struct.Struct("<8d")
"""One WallSegment on the wire: its fields in _SEGMENT_FIELDS order, float64 each."""
_SCENE = struct.Struct("<iB")
"""A side's WallScene (flags bit 5 left, bit 6 right): segment index, then bit 0 corner, bit 1 end present."""
_EVENT = struct.Struct("<BddiIddB")
"""A SceneEvent: kind, x, y, other, scans, travelled, confidence, confirmed."""
_EVENT_KINDS = ("concave", "convex", "doorway")


def _pack_event(e: SceneEvent) -> bytes:
    return _EVENT.pack(_EVENT_KINDS.index(e.kind), e.x, e.y, e.other, e.scans, e.travelled, e.confidence, bool(e.confirmed))


def _unpack_event(payload: memoryview, offset: int, what: str) -> tuple[SceneEvent, int]:
    kind, x, y, other, scans, travelled, confidence, confirmed = _unpack(_EVENT, payload, offset, what)
    _check_finite(what, x, y, travelled, confidence)
    if kind >= len(_EVENT_KINDS):
        raise DecodeError(f"{what}: kind {kind} is unknown")
    if confirmed > 1:
        raise DecodeError(f"{what}: confirmed is {confirmed}, must be 0 or 1")
    return trusted(SceneEvent, kind=_EVENT_KINDS[kind], x=x, y=y, other=other, scans=scans, travelled=travelled,
                                      confidence=confidence, confirmed=bool(confirmed)), offset + _EVENT.size


def _encode_walls(m: Walls) -> bytes:
    flags = ((m.left is not None) | (m.right is not None) << 1 | bool(m.blind) << 4
             | (m.scene_left is not None) << 5 | (m.scene_right is not None) << 6)
    parts = [_WALLS.pack(m.stamp, m.seq, m.front_distance, flags), _pack_str(m.frame_id), _pack_str(m.method)]
    for wall in (m.left, m.right):
        if wall is not None:
            parts.append(_FOLLOWED.pack(wall.distance, wall.angle, wall.segment))
    for scene in (m.scene_left, m.scene_right):  # where older decoders look for them
        if scene is not None:
            parts.append(_SCENE.pack(scene.segment, (scene.corner is not None) | (scene.end is not None) << 1))
            parts += [_pack_event(e) for e in (scene.corner, scene.end) if e is not None]
    parts.append(struct.pack("<I", len(m.segments)))
    pack = _SEGMENT.pack  # float64 each, as numpy's "<f8" array of the fields was (the same bytes, a third of the time)
    parts += [pack(s.x0, s.y0, s.x1, s.y1, s.r, s.theta, s.n_points, s.residual) for s in m.segments]
    return b"".join(parts)


def _decode_walls(payload: memoryview, offset: int) -> Walls:
    stamp, seq, front, flags = _unpack(_WALLS, payload, offset, "Walls header")
    offset += _WALLS.size
    problem = stamp_problem(stamp)  # the controller stamps its command with it
    if problem:
        raise DecodeError(problem)
    if math.isnan(front) or front < 0:
        raise DecodeError(f"front_distance is {front}, must be >= 0 or inf")
    if flags > 0b1111111:
        raise DecodeError(f"unknown Walls flags {flags:#x}")
    frame_id, offset = _read_str(payload, offset, "frame_id")
    method, offset = _read_str(payload, offset, "method")
    followed: dict[str, FollowedWall | None] = {"left": None, "right": None}
    for bit, side in ((1, "left"), (2, "right")):
        if flags & bit:
            distance, angle, segment = _unpack(_FOLLOWED, payload, offset, f"{side} wall")
            offset += _FOLLOWED.size
            _check_finite(f"{side} wall distance/angle", distance, angle)
            followed[side] = trusted(FollowedWall, side=side, distance=distance, angle=angle, segment=segment)
    for bit, layout, what in _RETIRED:
        if flags & bit:  # an old payload's retired field: checked for length, dropped
            _unpack(layout, payload, offset, what)
            offset += layout.size
    scenes: dict[str, WallScene | None] = {"left": None, "right": None}
    for bit, side in ((32, "left"), (64, "right")):
        if flags & bit:
            segment, present = _unpack(_SCENE, payload, offset, f"{side} scene")
            offset += _SCENE.size
            if present > 3:
                raise DecodeError(f"{side} scene: unknown presence bits {present:#x}")
            corner_e = end_e = None
            if present & 1:
                corner_e, offset = _unpack_event(payload, offset, f"{side} scene corner")
            if present & 2:
                end_e, offset = _unpack_event(payload, offset, f"{side} scene end")
            scenes[side] = trusted(WallScene, side=side, segment=segment, corner=corner_e, end=end_e)
    (n,) = _unpack(struct.Struct("<I"), payload, offset, "segment count")
    offset += 4
    if n > MAX_SEGMENTS:
        raise DecodeError(f"{n} segments exceed the limit of {MAX_SEGMENTS}")
    have = len(payload) - offset
    if have != n * 64:
        raise DecodeError(f"segments: count says {n} ({n * 64} bytes), payload holds {have} bytes")
    rows = np.frombuffer(payload, dtype="<f8", count=n * 8, offset=offset).reshape(n, 8)
    if not np.isfinite(rows).all():
        raise DecodeError("segments contain NaN or inf")
    segments = [
        trusted(WallSegment, x0=r[0], y0=r[1], x1=r[2], y1=r[3], r=r[4], theta=r[5], n_points=int(r[6]), residual=r[7])
        for r in rows.tolist()
    ]
    for side in ("left", "right"):
        wall = followed[side]
        if wall is not None and not 0 <= wall.segment < n:
            raise DecodeError(f"{side} wall names segment {wall.segment}, there are {n}")
        scene = scenes[side]
        if scene is not None:
            if not 0 <= scene.segment < n:
                raise DecodeError(f"{side} scene names segment {scene.segment}, there are {n}")
            for e in (scene.corner, scene.end):
                if e is not None and not -1 <= e.other < n:
                    raise DecodeError(f"{side} scene event names segment {e.other}, there are {n}")
    return trusted(Walls,
        stamp=stamp, seq=seq, frame_id=frame_id, method=method, segments=segments,
        left=followed["left"], right=followed["right"], front_distance=front,
        blind=bool(flags & 16), scene_left=scenes["left"], scene_right=scenes["right"],
    )


# --- DriveCommand ----------------------------------------------------------------------------

_DRIVE = struct.Struct("<dQddddd")


def _encode_drive(m: DriveCommand) -> bytes:
    return _DRIVE.pack(m.stamp, m.seq, m.speed, m.steering_angle, m.acceleration, m.jerk, m.steering_angle_velocity) + _pack_str(m.source)


def _decode_drive(payload: memoryview, offset: int) -> DriveCommand:
    stamp, seq, speed, steer, accel, jerk, sav = _unpack(_DRIVE, payload, offset, "DriveCommand")
    offset += _DRIVE.size
    problem = stamp_problem(stamp) or drive_problem(speed, steer, accel, jerk, sav)
    if problem:
        raise DecodeError(problem)
    source, offset = _read_str(payload, offset, "source")
    if offset != len(payload):
        raise DecodeError(f"{len(payload) - offset} trailing bytes after DriveCommand")
    return trusted(DriveCommand,
        stamp=stamp, seq=seq, source=source, speed=speed, steering_angle=steer,
        acceleration=accel, jerk=jerk, steering_angle_velocity=sav,
    )


# --- JSON-bodied messages --------------------------------------------------------------------


def _json_codec(model: type[M]) -> tuple[Callable[[M], bytes], Callable[[memoryview, int], M]]:
    def enc(m: M) -> bytes:
        return m.model_dump_json().encode("utf-8")

    def dec(payload: memoryview, offset: int) -> M:
        try:
            return model.model_validate_json(bytes(payload[offset:]))
        except ValidationError as exc:
            problems = format_validation_error(exc, model.__name__, limit=5)
            raise DecodeError(f"invalid {model.__name__}: {problems}") from None
        except (ValueError, json.JSONDecodeError) as exc:
            raise DecodeError(f"invalid {model.__name__} JSON: {exc}") from None

    return enc, dec


# --- kinds ------------------------------------------------------------------------------------


def _pin(table: tuple[tuple[type[BaseModel], int], ...]) -> dict[type[BaseModel], int]:
    """The kind table as a dict, refusing a type listed twice, an id used twice or one that does not
    fit the header's kind byte (raised at import, so a clash never reaches the wire)."""
    kinds: dict[type[BaseModel], int] = {}
    for model, kind in table:
        if model in kinds:
            raise ValueError(f"{model.__name__} has two kind ids, {kinds[model]} and {kind}")
        if not 1 <= kind <= 0xFF:
            raise ValueError(f"{model.__name__}: kind id {kind} does not fit the header's byte (1..255)")
        clash = next((m for m, k in kinds.items() if k == kind), None)
        if clash is not None:
            raise ValueError(f"kind id {kind} is both {clash.__name__} and {model.__name__}")
        kinds[model] = kind
    return kinds


KIND_IDS: dict[type[BaseModel], int] = _pin((
    # Struct-bodied hot-path messages.
    (LaserScan, 1),
    (Walls, 2),
    (DriveCommand, 3),
    # pydantic-JSON-bodied messages.
    (SafetyStatus, 16),
    (GroundTruth, 17),
    (ControllerState, 18),
    (MuxStatus, 19),
    (ServiceHealth, 20),
    (ParamReply, 21),
    (Odometry, 22),
    (RecoveryState, 23),
    (LogLine, 24),
))
"""Every message type's kind byte on the wire, pinned: recordings (MCAP) carry these numbers, so an
id is never changed or reused; a new type takes a new number (tests/test_codec.py holds the table)."""

_BODIES: dict[type[BaseModel], tuple[Callable, Callable]] = {
    LaserScan: (_encode_scan, _decode_scan),
    Walls: (_encode_walls, _decode_walls),
    DriveCommand: (_encode_drive, _decode_drive),
    **{m: _json_codec(m) for m in (SafetyStatus, GroundTruth, ControllerState, MuxStatus, ServiceHealth, ParamReply, Odometry, RecoveryState, LogLine)},
}
if _BODIES.keys() != KIND_IDS.keys():
    raise ValueError(f"codec bodies and kind ids name different types: {sorted(m.__name__ for m in _BODIES.keys() ^ KIND_IDS.keys())}")
_KINDS: dict[type[BaseModel], tuple[int, Callable, Callable]] = {m: (KIND_IDS[m], *_BODIES[m]) for m in KIND_IDS}
_NAMES = {kid: model.__name__ for model, kid in KIND_IDS.items()}


def encode(message: BaseModel) -> bytes:
    """Serialise a message with its header."""
    kind, enc, _ = _KINDS[type(message)]
    return _HEADER.pack(MAGIC, SCHEMA_VERSION, kind) + enc(message)


def decode(payload: bytes | bytearray | memoryview, expected: type[M]) -> M:
    """Parse ``payload`` as a message of type ``expected`` or raise DecodeError saying why."""
    view = memoryview(payload)
    if len(view) < _HEADER.size:
        raise DecodeError(f"payload of {len(view)} bytes is shorter than the {_HEADER.size}-byte header")
    magic, version, kind = _HEADER.unpack_from(view, 0)
    if magic != MAGIC:
        raise DecodeError(f"bad magic {bytes(magic)!r}, expected {MAGIC!r}: not a wallfollow message")
    if version != SCHEMA_VERSION:
        raise DecodeError(f"schema version {version}, this build speaks version {SCHEMA_VERSION}")
    want, _, dec = _KINDS[expected]
    if kind != want:
        raise DecodeError(f"message kind {kind} ({_NAMES.get(kind, 'unknown')}) where {expected.__name__} was expected")
    try:
        return dec(view, _HEADER.size)
    except DecodeError:
        raise
    except (struct.error, ValueError, OverflowError) as exc:
        raise DecodeError(f"malformed {expected.__name__}: {exc}") from None
