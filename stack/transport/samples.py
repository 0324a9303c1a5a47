"""What subscriptions hand out: raw samples, decoded samples, and the decoding step."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from stack.messages import Message
from stack.messages.topics import MessageError, Topic, decode
from stack.transport.ratelimit import RateLimiter
from stack.transport.stats import BusStats

M = TypeVar("M", bound=Message)

OCTET_STREAM = "application/octet-stream"


@dataclass(frozen=True, slots=True)
class RawSample:
    """Bytes as they came off the bus, with the key, encoding and times.

    ``timestamp_ns`` is the publisher's timestamp (Zenoh HLC, epoch nanoseconds) or
    None; ``received_ns`` is the local ``time.time_ns()`` on arrival; ``latched`` marks
    a sample published before the subscription (or ``get_latched``) asked, which
    therefore came from a publisher's cache of a latched topic, not live.
    """

    key: str
    payload: bytes
    encoding: str
    timestamp_ns: int | None
    received_ns: int
    latched: bool = False


@dataclass(frozen=True, slots=True)
class Sample(Generic[M]):
    """A decoded message with the raw sample it came from."""

    topic: Topic[M]
    msg: M
    raw: RawSample

    @property
    def key(self) -> str:
        return self.raw.key

    @property
    def timestamp_ns(self) -> int | None:
        return self.raw.timestamp_ns

    @property
    def received_ns(self) -> int:
        return self.raw.received_ns


class Decoder:
    """Decodes for readers: a valid payload is counted as ``decoded``; an invalid one is
    counted in ``decode_errors``, one over its topic's ``max_payload_bytes`` in
    ``too_large`` (before any parsing); either is warned about (rate-limited, never
    written on a real-time thread) and dropped, never raised. A bad payload costs time
    bounded by the topic's limit, whichever thread decodes it (the dispatcher, or a
    node's own in queue and direct mode), and its error text is bounded too."""

    def __init__(self, stats: BusStats, warn: RateLimiter) -> None:
        self._stats = stats
        self._warn = warn

    def too_large(self, topic: Topic[Any], key: str, size: int) -> None:
        """Count and warn about a payload of ``size`` B over the topic's limit (the decoding
        step, or a transport that checks the size before copying the payload)."""
        limit = topic.max_payload_bytes
        self._stats.add(topic.name, "too_large", error=f"{size} B over the limit of {limit} B")
        self._warn.warn(
            f"{topic.name}/too_large",
            "%s: dropped a payload of %d B unread: over the topic's limit of %d B",
            key, size, limit,
        )

    def decode(self, topic: Topic[M], raw: RawSample) -> Sample[M] | None:
        size = len(raw.payload)
        if size > topic.max_payload_bytes:
            self.too_large(topic, raw.key, size)
            return None
        try:
            msg = decode(topic, raw.payload)
        except MessageError as err:
            text = str(err)  # bounded: decode() summarises
            self._stats.add(topic.name, "decode_errors", error=text)
            self._warn.warn(topic.name, "%s: dropped an invalid payload (%d B): %s",
                            raw.key, size, text)
            return None
        self._stats.add(topic.name, "decoded")
        return Sample(topic, msg, raw)
