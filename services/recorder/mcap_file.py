"""MCAP files of a stack's traffic: write raw wire payloads (+ JSON mirrors), read them back.

No zenoh here: record.py and replay.py are the network side.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import IO, Iterator

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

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
        self._mirror: dict[str, int | None] = {}

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        if (name, encoding) not in self._schemas:
            self._schemas[(name, encoding)] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return self._schemas[(name, encoding)]

    def _channels(self, key: str) -> tuple[channels.Channel, int, int | None]:
        if key not in self._raw:
            ch = channels.classify(key)
            sid = self._schema(ch.schema_name, channels.SCHEMA_ENCODING, channels.raw_schema_text(ch))
            cid = self._writer.register_channel(topic=key, message_encoding=channels.RAW_ENCODING, schema_id=sid,
                                                metadata={"wire": "json" if ch.wire_json else "codec"})
            self._raw[key] = (ch, cid)
            mirror = channels.mirror(ch) if self.json_mirror else None
            if mirror is None:
                self._mirror[key] = None
            else:
                msid = self._schema(mirror[0], "jsonschema", mirror[1])
                self._mirror[key] = self._writer.register_channel(topic=channels.JSON_MIRROR_PREFIX + key, message_encoding="json", schema_id=msid)
        ch, cid = self._raw[key]
        return ch, cid, self._mirror[key]

    def add(self, key: str, payload: bytes, log_time_ns: int) -> None:
        ch, cid, mid = self._channels(key)
        n = self.counts.get(key, 0)
        self._writer.add_message(channel_id=cid, log_time=log_time_ns, data=payload, publish_time=log_time_ns, sequence=n)
        self.counts[key] = n + 1
        if mid is not None:
            try:
                self._writer.add_message(channel_id=mid, log_time=log_time_ns, data=channels.mirror_payload(ch, payload),
                                         publish_time=log_time_ns, sequence=n)
            except (DecodeError, ValueError):
                self.mirror_errors += 1  # the raw payload is kept; only its JSON view is missing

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
