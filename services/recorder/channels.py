"""What each key of a running stack holds, for recording: message type, MCAP schema, and a JSON
mirror Foxglove can show.

Raw channels keep the exact wire payload (message encoding ``wallfollow``, schema name
``wallfollow.<Type>``) so a replay is bit-identical. Mirror channels (topic ``foxglove/<key>``,
message encoding ``json``) carry the same message as JSON with a JSON schema: scans as
``foxglove.LaserScan`` (the 3D panel draws them), everything else as the pydantic model's JSON
(Raw Messages and Plot panels). JSON has no inf/NaN, so the mirror writes non-finite numbers as null;
mirrored scan ranges are rounded to 0.1 mm.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel

from schemas.codec import SCHEMA_VERSION, decode
from schemas.messages import LaserScan, ParamReply, ServiceHealth
from schemas.topics import ROOT, TOPICS

RAW_ENCODING = "wallfollow"
SCHEMA_ENCODING = "wallfollow-wire"
JSON_MIRROR_PREFIX = "foxglove/"


@dataclass(frozen=True)
class Channel:
    key: str
    name: str
    """Topic path under wf/<car>/ (e.g. ``scan``, ``health/mux``)."""
    message: type[BaseModel] | None
    """None: unknown key, recorded as bytes and never decoded."""
    wire_json: bool = False
    """The payload itself is JSON (params_state), not the binary codec."""

    @property
    def schema_name(self) -> str:
        return f"wallfollow.{self.message.__name__}" if self.message is not None else "wallfollow.bytes"


_BY_NAME = {t.name: t.message for t in TOPICS}


def split_key(key: str) -> tuple[str, str] | None:
    """'wf/car0/drive/out' -> ('car0', 'drive/out'); None when not a wallfollow key."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT:
        return None
    return parts[1], parts[2]


def classify(key: str) -> Channel:
    split = split_key(key)
    name = split[1] if split else key
    if name in _BY_NAME:
        return Channel(key, name, _BY_NAME[name])
    if name.startswith("health/"):
        return Channel(key, name, ServiceHealth)
    if name.startswith("params_state/"):
        return Channel(key, name, ParamReply, wire_json=True)
    return Channel(key, name, None)


def raw_schema_text(channel: Channel) -> bytes:
    """The raw channel's schema record: which codec and version read it, plus the JSON schema."""
    doc = {"codec": "schemas.codec" if not channel.wire_json else "json", "schema_version": SCHEMA_VERSION}
    if channel.message is not None:
        doc["json_schema"] = channel.message.model_json_schema()
    return json.dumps(doc).encode()


def _finite_or_none(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_none(v) for v in value]
    return value


FOXGLOVE_LASERSCAN_SCHEMA = {
    "title": "foxglove.LaserScan",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {
            "position": {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}},
            "orientation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}},
        }},
        "start_angle": {"type": "number"},
        "end_angle": {"type": "number"},
        "ranges": {"type": "array", "items": {"type": ["number", "null"]}},
        "intensities": {"type": "array", "items": {"type": "number"}},
    },
}


def foxglove_scan(scan: LaserScan) -> dict:
    sec = math.floor(scan.stamp)
    # 0.1 mm is far below any LiDAR's noise and halves the JSON cost (shorter float reprs).
    ranges = np.round(np.where(np.isfinite(scan.ranges), scan.ranges, np.nan).astype(float), 4)
    return {
        "timestamp": {"sec": int(sec), "nsec": int((scan.stamp - sec) * 1e9)},
        "frame_id": scan.frame_id,
        "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "start_angle": scan.angle_min,
        "end_angle": scan.angle_min + (scan.ranges.size - 1) * scan.angle_increment,
        "ranges": [None if math.isnan(r) else r for r in ranges.tolist()],
        "intensities": np.round(scan.intensities.astype(float), 4).tolist(),
    }


def mirror(channel: Channel) -> tuple[str, bytes] | None:
    """(schema name, JSON schema) of the channel's JSON mirror, or None if it has none."""
    if channel.message is None:
        return None
    if channel.message is LaserScan:
        return "foxglove.LaserScan", json.dumps(FOXGLOVE_LASERSCAN_SCHEMA).encode()
    return f"wallfollow.{channel.message.__name__}", json.dumps(channel.message.model_json_schema()).encode()


def mirror_payload(channel: Channel, payload: bytes) -> bytes:
    """The JSON mirror of one raw payload (raises DecodeError/ValueError on a bad payload)."""
    if channel.wire_json:
        message = channel.message.model_validate_json(payload)
    else:
        message = decode(payload, channel.message)
    if isinstance(message, LaserScan):
        doc = foxglove_scan(message)
    else:
        doc = _finite_or_none(message.model_dump(mode="python"))
        doc = json.loads(json.dumps(doc, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o)))
    return json.dumps(doc, allow_nan=False).encode()
