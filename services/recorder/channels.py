"""What each key of a running stack holds, for recording: message type, MCAP schema, and a JSON
mirror Foxglove can show.

Raw channels keep the exact wire payload (message encoding ``wallfollow``, schema name
``wallfollow.<Type>``) so a replay is bit-identical. Mirror channels (topic ``foxglove/<key>``,
message encoding ``json``) carry the same message as JSON with a JSON schema: scans as
``foxglove.LaserScan`` (the 3D panel draws them), everything else as the pydantic model's JSON
(Raw Messages and Plot panels), plus the derived scene, frames, map and log: the conversions are
services/foxglove/convert.py's, the same as the live ``foxglove`` service's. JSON has no inf/NaN, so
the mirror writes non-finite numbers as null; mirrored scan ranges are rounded to 0.1 mm.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from pydantic import BaseModel

from schemas.codec import SCHEMA_VERSION
from schemas.messages import LogLine, ParamReply, ServiceHealth
from schemas.topics import ROOT, TOPICS
from services.foxglove import convert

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
    if name.startswith("log/"):
        return Channel(key, name, LogLine)
    if name.startswith("params_state/"):
        return Channel(key, name, ParamReply, wire_json=True)
    return Channel(key, name, None)


def raw_schema_text(channel: Channel) -> bytes:
    """The raw channel's schema record: which codec and version read it, plus the JSON schema."""
    doc = {"codec": "schemas.codec" if not channel.wire_json else "json", "schema_version": SCHEMA_VERSION}
    if channel.message is not None:
        doc["json_schema"] = channel.message.model_json_schema()
    return json.dumps(doc).encode()


def mirror(channel: Channel) -> tuple[str, bytes] | None:
    """(schema name, JSON schema) of the channel's JSON mirror, or None if it has none."""
    if channel.message is None:
        return None
    name = convert.schema_name(channel.message)
    return name, convert.schema_for(name, channel.message)
