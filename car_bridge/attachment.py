"""The 33-byte attachment rmw_zenoh puts on every sample (and its subscribers require).

Layout (zenoh's serializer): int64 LE sequence number, int64 LE source timestamp in ns, then the
16-byte publisher GID as a length-prefixed byte array: one LEB128 byte 16, then the 16 bytes.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

SIZE = 33
GID_SIZE = 16
_HEAD = struct.Struct("<qqB")


@dataclass(frozen=True)
class Attachment:
    sequence: int
    timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        if len(self.gid) != GID_SIZE:
            raise ValueError(f"GID must be {GID_SIZE} bytes, got {len(self.gid)}")
        return _HEAD.pack(self.sequence, self.timestamp_ns, GID_SIZE) + self.gid


def decode(raw: bytes | memoryview) -> Attachment:
    data = bytes(raw)
    if len(data) != SIZE:
        raise ValueError(f"rmw_zenoh attachment must be {SIZE} bytes, got {len(data)}")
    seq, ts, n = _HEAD.unpack_from(data, 0)
    if n != GID_SIZE:
        raise ValueError(f"rmw_zenoh attachment GID length byte is {n}, expected {GID_SIZE}")
    return Attachment(seq, ts, data[_HEAD.size:])


def new_gid() -> bytes:
    return os.urandom(GID_SIZE)
