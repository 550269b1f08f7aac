"""MCAP files of a stack's traffic: write raw wire payloads (+ JSON mirrors), read them back.

No zenoh here: record.py and replay.py are the network side.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import IO, Iterator

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from services.foxglove import convert
from services.recorder import channels
from schemas.codec import DecodeError

PROFILE = "wallfollow"


@dataclass
class RecordingWriter:
    """Adds samples by key; registers schemas and channels the first time a key appears."""

    stream: IO[bytes]
    json_mirror: bool = True
    counts: dict[str, int] = field(default_factory=dict)
    mirror_errors: int = 0

    def __post_init__(self) -> None:
        self._writer = Writer(self.stream, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="wallfollow-recorder")
        self._schemas: dict[tuple[str, str], int] = {}
        self._raw: dict[str, tuple[channels.Channel, int]] = {}
        self._json: dict[str, int] = {}
        self._views: dict[str, convert.View] = {}
        """One Foxglove view per car: the mirrors plus the derived scene, frames and log."""
        self._seq: dict[str, int] = {}

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        if (name, encoding) not in self._schemas:
            self._schemas[(name, encoding)] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return self._schemas[(name, encoding)]

    def _channel(self, key: str) -> tuple[channels.Channel, int]:
        if key not in self._raw:
            ch = channels.classify(key)
            sid = self._schema(ch.schema_name, channels.SCHEMA_ENCODING, channels.raw_schema_text(ch))
            cid = self._writer.register_channel(topic=key, message_encoding=channels.RAW_ENCODING, schema_id=sid,
                                                metadata={"wire": "json" if ch.wire_json else "codec"})
            self._raw[key] = (ch, cid)
        return self._raw[key]

    def _view(self, key: str) -> convert.View:
        split = channels.split_key(key)
        prefix = channels.JSON_MIRROR_PREFIX + (f"{channels.ROOT}/{split[0]}/" if split else "")
        if prefix not in self._views:
            self._views[prefix] = convert.View(prefix)
        return self._views[prefix]

    def _json_channel(self, out: convert.Out, message: type | None) -> int:
        if out.topic not in self._json:
            sid = self._schema(out.schema_name, convert.JSONSCHEMA, convert.schema_for(out.schema_name, message))
            self._json[out.topic] = self._writer.register_channel(topic=out.topic, message_encoding=convert.JSON, schema_id=sid)
        return self._json[out.topic]

    def add(self, key: str, payload: bytes, log_time_ns: int) -> None:
        ch, cid = self._channel(key)
        n = self.counts.get(key, 0)
        self._writer.add_message(channel_id=cid, log_time=log_time_ns, data=payload, publish_time=log_time_ns, sequence=n)
        self.counts[key] = n + 1
        if not self.json_mirror or ch.message is None:
            return
        try:
            outs = self._view(key).convert_payload(ch.name, ch.message, payload, ch.wire_json)
            encoded = [(out, out.data()) for out in outs]
        except (DecodeError, ValueError):
            self.mirror_errors += 1  # the raw payload is kept; only its JSON view is missing
            return
        for i, (out, data) in enumerate(encoded):
            mid = self._json_channel(out, ch.message if i == 0 else None)
            seq = self._seq.get(out.topic, 0)
            self._seq[out.topic] = seq + 1
            self._writer.add_message(channel_id=mid, log_time=log_time_ns, data=data, publish_time=log_time_ns, sequence=seq)

    def finish(self) -> None:
        self._writer.finish()


@dataclass(frozen=True)
class Sample:
    key: str
    payload: bytes
    log_time_ns: int


def read_samples(stream: IO[bytes], names: set[str] | None = None) -> Iterator[Sample]:
    """Raw samples in log-time order; ``names`` filters by topic path under wf/<car>/."""
    reader = make_reader(stream)
    for _schema, channel, message in reader.iter_messages(log_time_order=True):
        if channel.message_encoding != channels.RAW_ENCODING:
            continue
        if names is not None:
            split = channels.split_key(channel.topic)
            if split is None or split[1] not in names:
                continue
        yield Sample(channel.topic, message.data, message.log_time)


def summary(stream: IO[bytes]) -> dict[str, int]:
    """Message count per topic (raw and mirror channels)."""
    s = make_reader(stream).get_summary()
    if s is None or s.statistics is None:
        return {}
    return {s.channels[cid].topic: n for cid, n in s.statistics.channel_message_counts.items()}
