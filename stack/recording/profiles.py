"""Recording profiles: how each bus topic is written to MCAP, and how it is read back.

A :class:`Profile` maps a registry topic to a :class:`Codec`: the channel's type
(:class:`ChannelType`: schema name, schema encoding, schema bytes, message encoding, the
fields of MCAP's Schema and Channel records) and the function from a bus payload (the
topic's JSON, and its decoded message when the codec needs one) to the bytes recorded.
The recorder and the live view ask the profile once per key; a new profile (a ``ros2``
one writing ``ros2msg`` schemas and ``cdr`` messages) is one more class in
:data:`PROFILES`.

- ``foxglove`` (the default): the Foxglove-typed topics (``foxglove.LaserScan``,
  ``Grid``, ``SceneUpdate``, ``PoseInFrame``, ``FrameTransform``, ``Log``) as protobuf
  with foxglove-sdk's schemas (:mod:`stack.messages.foxglove_proto`), where +inf (a beam
  with no return) is a legal value; antfield's own topics as their JSON with their JSON
  schema. A JSON payload holding ``null`` is always decoded: the recorder writes it only
  if its model accepts the ``null`` there, and the model's JSON schema (pydantic's) then
  allows it, so no channel carries a non-finite float as ``null`` against its schema.
- ``json``: every topic's bus payload as it came, with JSON schemas (the format before
  the ``foxglove`` profile; nothing is re-encoded). Its
  ``foxglove.LaserScan`` schema lets a range be ``null`` (no return), which Foxglove's own
  schema forbids, so that the file stays valid against the schema it carries.

Reading goes by what a file says, not by a profile: :func:`bus_decoder` turns a channel's
messages back into the bus's JSON from the channel's own schema record (a protobuf
channel is parsed against the FileDescriptorSet the file carries), so files of either
profile, and those written before profiles, replay alike.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from typing import Any, ClassVar, Protocol

from stack.errors import UnknownName
from stack.messages import Message
from stack.messages import foxglove_proto as fp
from stack.messages.topics import MODELS, Topic, encode, json_schema, json_schema_bytes

JSON_SCHEMA_ENCODING = "jsonschema"
JSON_MESSAGE_ENCODING = "json"
DEFAULT_PROFILE = "foxglove"


@dataclass(frozen=True)
class ChannelType:
    """What an MCAP channel of a topic declares: the Schema record's name, encoding and
    data, and the Channel record's message encoding (MCAP's well-known encodings:
    ``jsonschema``/``json``, ``protobuf``/``protobuf``, ``ros2msg``/``cdr``)."""

    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str


class Codec(Protocol):
    """One topic's channel type and its bus payload -> recorded bytes."""

    @property
    def channel(self) -> ChannelType: ...

    def must_decode(self, payload: bytes) -> bool:
        """Whether :meth:`encode` needs this payload's decoded message (the recorder then
        decodes it, whatever its sampling says)."""
        ...

    def encode(self, payload: bytes, message: Message | None) -> bytes:
        """The recorded bytes; ``message`` is the decoded payload when the recorder decoded
        it (always when :meth:`must_decode` said so). MessageError if it cannot be written."""
        ...


class Profile(Protocol):
    """A recording profile: one codec per registry topic."""

    @property
    def name(self) -> str:
        """What ``--profile`` calls it."""
        ...

    @property
    def mcap_profile(self) -> str:
        """The MCAP header's ``profile`` (``""``: no well-known profile; ``ros2`` for rosbag2)."""
        ...

    def codec(self, topic: Topic[Any]) -> Codec:
        """The topic's channel type and payload conversion (the same object every call)."""
        ...


@dataclass(frozen=True)
class JsonCodec:
    """The bus payload as it came, JSON with a JSON schema. A payload holding ``null``
    (where a non-finite float would be) must be decoded, and so validated against its
    model, before it is written."""

    channel: ChannelType

    def must_decode(self, payload: bytes) -> bool:
        return b"null" in payload

    def encode(self, payload: bytes, message: Message | None) -> bytes:
        return payload


@dataclass(frozen=True)
class FoxgloveProtobufCodec:
    """A Foxglove-typed topic written as protobuf by foxglove-sdk."""

    channel: ChannelType

    def must_decode(self, payload: bytes) -> bool:
        return True

    def encode(self, payload: bytes, message: Message | None) -> bytes:
        if message is None:  # the recorder always decodes first; a direct caller may not
            raise ValueError("FoxgloveProtobufCodec.encode needs the decoded message")
        return fp.encode_proto(message, payload)


def json_codec(topic: Topic[Any], *, schema: bytes | None = None) -> JsonCodec:
    """A topic's JSON codec, with the registry's JSON schema unless ``schema`` is given."""
    data = json_schema_bytes(topic) if schema is None else schema
    return JsonCodec(ChannelType(topic.schema_name, JSON_SCHEMA_ENCODING, data,
                                 JSON_MESSAGE_ENCODING))


@dataclass(frozen=True)
class FoxgloveProfile:
    """Foxglove-typed topics as protobuf (foxglove-sdk), antfield's own as JSON."""

    name: str = "foxglove"
    mcap_profile: str = ""
    _codecs: dict[str, Codec] = field(default_factory=dict, compare=False, repr=False)

    def codec(self, topic: Topic[Any]) -> Codec:
        got = self._codecs.get(topic.name)
        if got is None:
            if topic.schema_name in fp.MODELS:
                s = fp.proto_schema(topic.schema_name)
                got = FoxgloveProtobufCodec(
                    ChannelType(s.name, s.encoding, s.data, fp.MESSAGE_ENCODING))
            else:
                got = json_codec(topic)
            self._codecs[topic.name] = got
        return got


def _nullable_ranges_schema() -> bytes:
    schema = copy.deepcopy(json_schema("foxglove.LaserScan"))
    schema["properties"]["ranges"]["items"] = {
        "type": ["number", "null"],
        "description": "null: no return (+inf on the bus; JSON has no infinity)",
    }
    return json.dumps(schema, separators=(",", ":")).encode()


@dataclass(frozen=True)
class JsonProfile:
    """Every topic's bus payload as it came, with JSON schemas."""

    name: str = "json"
    mcap_profile: str = ""
    NULLABLE: ClassVar[frozenset[str]] = frozenset({"foxglove.LaserScan"})
    _codecs: dict[str, Codec] = field(default_factory=dict, compare=False, repr=False)

    def codec(self, topic: Topic[Any]) -> Codec:
        got = self._codecs.get(topic.name)
        if got is None:
            if topic.schema_name in self.NULLABLE:
                got = json_codec(topic, schema=_nullable_ranges_schema())
            else:
                got = json_codec(topic)
            self._codecs[topic.name] = got
        return got


PROFILES: dict[str, Callable[[], Profile]] = {
    "foxglove": FoxgloveProfile,
    "json": JsonProfile,
}
"""Profile name -> constructor (``antfield record --profile NAME``)."""


@cache
def get_profile(name: str) -> Profile:
    """The profile called ``name`` (one shared instance); UnknownName lists the known ones."""
    try:
        return PROFILES[name]()
    except KeyError:
        raise UnknownName("recording profile", name, list(PROFILES)) from None


# --- reading back ----------------------------------------------------------------------------

BusDecoder = Callable[[bytes], bytes]
"""Recorded bytes of one channel -> the bus's JSON payload."""


def bus_decoder(schema_name: str, schema_encoding: str, schema_data: bytes,
                message_encoding: str) -> BusDecoder | None:
    """How a channel's recorded messages become the bus's payloads again, from the
    channel's own schema record: None when they are the bus's bytes already (JSON), a
    protobuf decoder for a Foxglove type antfield carries (MessageError for a schema
    that does not hold it). Other encodings (None too) are left as recorded."""
    if message_encoding != fp.MESSAGE_ENCODING or schema_encoding != fp.SCHEMA_ENCODING:
        return None
    model = fp.MODELS.get(schema_name)
    if model is None or MODELS.get(schema_name) is not model:
        return None  # a protobuf type the bus has no topic for: kept as recorded
    decoder = fp.ProtoDecoder(schema_name, schema_data)

    def to_bus(data: bytes) -> bytes:
        return encode(decoder.message(data))

    return to_bus

