"""rmw_zenoh's per-sample attachment: sequence number, source timestamp, source GID.

ros2/rmw_zenoh ``docs/design.md`` ("Publishers") and ``attachment_helpers.cpp``: every
sample a ROS 2 publisher puts carries an attachment written with Zenoh's serializer
(``zenoh::ext::Serializer``): the sequence number (int64), the source timestamp (int64,
nanoseconds since the UNIX epoch), then the 16-byte GID as a serialized byte sequence, so
on the wire 8 + 8 bytes little-endian, one length byte (16) and the 16 bytes. Here the
same serializer does it (``zenoh.ext.z_serialize``), so the bytes are Zenoh's own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import zenoh
import zenoh.ext

from stack.errors import TransportError

GID_SIZE = 16
"""``RMW_GID_STORAGE_SIZE``."""
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE

_ZX: Any = zenoh.ext


@dataclass(frozen=True)
class Attachment:
    """One sample's attachment."""

    sequence_number: int
    source_timestamp_ns: int
    source_gid: bytes

    def __post_init__(self) -> None:
        if len(self.source_gid) != GID_SIZE:
            raise TransportError(
                f"attachment: a GID is {GID_SIZE} bytes, got {len(self.source_gid)}"
            )

    def encode(self) -> bytes:
        """The attachment's bytes, as rmw_zenoh writes them."""
        z = _ZX.z_serialize(
            (_ZX.Int64(self.sequence_number), _ZX.Int64(self.source_timestamp_ns),
             bytes(self.source_gid))
        )
        return bytes(z.to_bytes())


def decode_attachment(data: bytes | bytearray | memoryview | None) -> Attachment:
    """The attachment of a received sample; TransportError if there is none or it is not
    rmw_zenoh's (rmw_zenoh drops such a sample too)."""
    if data is None:
        raise TransportError("attachment: the sample has none (not from an rmw_zenoh publisher)")
    raw = bytes(data)
    if len(raw) != ATTACHMENT_SIZE:
        raise TransportError(f"attachment: {len(raw)} bytes, rmw_zenoh's is {ATTACHMENT_SIZE}")
    try:
        seq, stamp, gid = _ZX.z_deserialize(tuple[_ZX.Int64, _ZX.Int64, bytes], zenoh.ZBytes(raw))
    except Exception as err:  # zenoh.ext.ZDeserializeError, with the reason
        raise TransportError(f"attachment: not rmw_zenoh's layout: {err}") from None
    return Attachment(int(seq), int(stamp), bytes(gid))


