"""Recording profiles: how each bus topic is written to MCAP, and how it is read back.

A :class:`Profile` maps a registry topic to a :class:`Codec`: the channel's type
(:class:`ChannelType`: schema name, schema encoding, schema bytes, message encoding, the
fields of MCAP's Schema and Channel records) and the function from a bus payload (the
topic's JSON, and its decoded message when the codec needs one) to the bytes recorded.
The recorder and the live view ask the profile once per key; a new profile is one more
class in :data:`PROFILES`. A profile also names each key's channel
(:meth:`Profile.channel_of`: the key itself, or a ROS 2 name); a channel named otherwise
than its key carries the key in its metadata (:data:`KEY_CHANNEL_KEY`), which is how
readers give the bus's keys back.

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
- ``ros2``: what rosbag2 reads (MCAP profile ``ros2``, ``ros2msg`` schemas, ``cdr``
  messages, ``offered_qos_profiles`` in each channel's metadata): the standard topics in
  ROS 2 Jazzy's types and names (``/map``, ``/scan``, ``/odom``, ``/plan``, ``/cmd_vel``,
  ``/clock``, ``/tf``, ``/goal_pose``), every other registered topic under its own name as
  ``std_msgs/msg/String`` carrying its JSON: :func:`stack.ros2.convert.bus_to_ros2`'s
  conversion, the one ``antfield export --profile ros2`` writes. A key outside the
  registry has no ROS 2 type: it is refused and listed in ``recorder/rejected``.

Reading goes by what a file says, not by a profile: :func:`bus_decoder` turns a channel's
messages back into the bus's JSON from the channel's own schema record (a protobuf
channel is parsed against the FileDescriptorSet the file carries, a ``cdr`` channel with
rosbags against the ROS 2 definition it carries, reversed by
:func:`stack.ros2.convert.ros2_to_bus`), so files of every profile, and those written
before profiles, replay alike. The ``ros2`` profile's standard types do not hold every
field of the bus's messages (:data:`stack.ros2.convert.LOST_ON_THE_WAY`).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from typing import Any, ClassVar, Protocol

from stack.errors import AntfieldError, ConfigError, UnknownName
from stack.messages import Message
from stack.messages import foxglove_proto as fp
from stack.messages.topics import (
    MODELS,
    TOPICS,
    MessageError,
    Topic,
    encode,
    json_schema,
    json_schema_bytes,
    split_key,
)

JSON_SCHEMA_ENCODING = "jsonschema"
JSON_MESSAGE_ENCODING = "json"
DEFAULT_PROFILE = "foxglove"
ROS2_SCHEMA_ENCODING = "ros2msg"
ROS2_MESSAGE_ENCODING = "cdr"
KEY_CHANNEL_KEY = "antfield.key"
"""Channel metadata: the bus key of a channel whose MCAP topic is not the key (the ``ros2``
profile's ``/scan`` holds ``antfield/<ns>/scan``)."""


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

    @property
    def writes_unregistered(self) -> bool:
        """Whether a key outside the registry is written as it came (no schema, or its own
        encoding); if not, its samples are refused."""
        ...

    def codec(self, topic: Topic[Any]) -> Codec:
        """The topic's channel type and payload conversion (the same object every call)."""
        ...

    def channel_of(self, key: str, namespace: str | None) -> tuple[str, dict[str, str]]:
        """The MCAP topic and the channel metadata of a bus key, the recorder recording
        ``namespace`` (None: every namespace)."""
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
class _CodecCache:
    """What the profiles share: one codec per topic, made once (:meth:`make_codec`),
    and channels named by their bus keys unless a profile names them otherwise."""

    _codecs: dict[str, Codec] = field(default_factory=dict, compare=False, repr=False)

    def make_codec(self, topic: Topic[Any]) -> Codec:
        raise NotImplementedError

    def codec(self, topic: Topic[Any]) -> Codec:
        got = self._codecs.get(topic.name)
        if got is None:
            got = self._codecs[topic.name] = self.make_codec(topic)
        return got

    def channel_of(self, key: str, namespace: str | None) -> tuple[str, dict[str, str]]:
        return key, {}


@dataclass(frozen=True)
class FoxgloveProfile(_CodecCache):
    """Foxglove-typed topics as protobuf (foxglove-sdk), antfield's own as JSON."""

    name: str = "foxglove"
    mcap_profile: str = ""
    writes_unregistered: bool = True

    def make_codec(self, topic: Topic[Any]) -> Codec:
        if topic.schema_name in fp.MODELS:
            s = fp.proto_schema(topic.schema_name)
            return FoxgloveProtobufCodec(
                ChannelType(s.name, s.encoding, s.data, fp.MESSAGE_ENCODING))
        return json_codec(topic)


def _nullable_ranges_schema() -> bytes:
    schema = copy.deepcopy(json_schema("foxglove.LaserScan"))
    schema["properties"]["ranges"]["items"] = {
        "type": ["number", "null"],
        "description": "null: no return (+inf on the bus; JSON has no infinity)",
    }
    return json.dumps(schema, separators=(",", ":")).encode()


@dataclass(frozen=True)
class JsonProfile(_CodecCache):
    """Every topic's bus payload as it came, with JSON schemas."""

    name: str = "json"
    mcap_profile: str = ""
    NULLABLE: ClassVar[frozenset[str]] = frozenset({"foxglove.LaserScan"})
    writes_unregistered: bool = True

    def make_codec(self, topic: Topic[Any]) -> Codec:
        if topic.schema_name in self.NULLABLE:
            return json_codec(topic, schema=_nullable_ranges_schema())
        return json_codec(topic)


@dataclass(frozen=True)
class Ros2Codec:
    """A registered topic written as the ROS 2 message rosbag2 stores
    (:func:`stack.ros2.convert.ros2_of_message`, CDR by rosbags)."""

    channel: ChannelType
    topic: str

    def must_decode(self, payload: bytes) -> bool:
        return True

    def encode(self, payload: bytes, message: Message | None) -> bytes:
        try:
            rc = _rc()
            if message is None:  # the recorder always decodes first; a direct caller may not
                return bytes(rc.bus_to_ros2(self.topic, payload).cdr)
            return bytes(rc.serialize(rc.ros2_of_message(self.topic, message)))
        except MessageError:
            raise
        except (ConfigError, ValueError, OverflowError) as err:  # e.g. a grid ROS cannot hold
            raise MessageError(self.topic, f"no ROS 2 message of it: {err}") from None


@dataclass(frozen=True)
class Ros2Profile(_CodecCache):
    """What rosbag2 reads: ROS 2 types and names, ``ros2msg`` schemas, ``cdr`` messages,
    ``offered_qos_profiles`` per channel; the conversion is ``antfield export``'s."""

    name: str = "ros2"
    mcap_profile: str = "ros2"
    writes_unregistered: bool = False

    def make_codec(self, topic: Topic[Any]) -> Codec:
        msgtype = _rc().ros2_type(topic.name)
        return Ros2Codec(ChannelType(msgtype, ROS2_SCHEMA_ENCODING,
                                     _rc().msgdef(msgtype).encode(), ROS2_MESSAGE_ENCODING),
                         topic.name)

    def channel_of(self, key: str, namespace: str | None) -> tuple[str, dict[str, str]]:
        """``antfield/<ns>/path`` -> ``/plan`` (export's names) in the recorded namespace,
        ``/<ns>/plan`` (a ROS 2 namespace) in any other or when recording every one."""
        try:
            ns, name = split_key(key)
        except AntfieldError:
            return key, {}
        ros = _rc().ros2_name(name)
        topic = ros if ns == namespace else f"/{ns}{ros}"
        return topic, {_rc().QOS_METADATA: _rc().offered_qos(ros)}


PROFILES: dict[str, Callable[[], Profile]] = {
    "foxglove": FoxgloveProfile,
    "json": JsonProfile,
    "ros2": Ros2Profile,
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

def _rc() -> Any:
    """:mod:`stack.ros2.convert`, imported on first use: rosbags' type stores cost a
    reader or recorder of the other profiles nothing."""
    from stack.ros2 import convert

    return convert


BusDecoder = Callable[[bytes], bytes]
"""Recorded bytes of one channel -> the bus's JSON payload."""


def bus_decoder(schema_name: str, schema_encoding: str, schema_data: bytes,
                message_encoding: str, key: str = "") -> BusDecoder | None:
    """How a channel's recorded messages become the bus's payloads again, from the
    channel's own schema record: None when they are the bus's bytes already (JSON), a
    protobuf decoder for a Foxglove type antfield carries (MessageError for a schema
    that does not hold it), a ROS 2 decoder for a ``cdr`` channel of a registered topic
    (``key``, the channel's bus key) whose definition is the ROS 2 Jazzy one antfield
    writes. Other encodings and definitions (None too) are left as recorded."""
    if message_encoding == ROS2_MESSAGE_ENCODING and schema_encoding == ROS2_SCHEMA_ENCODING:
        return _ros2_decoder(schema_name, schema_data, key)
    if message_encoding != fp.MESSAGE_ENCODING or schema_encoding != fp.SCHEMA_ENCODING:
        return None
    model = fp.MODELS.get(schema_name)
    if model is None or MODELS.get(schema_name) is not model:
        return None  # a protobuf type the bus has no topic for: kept as recorded
    decoder = fp.ProtoDecoder(schema_name, schema_data)

    def to_bus(data: bytes) -> bytes:
        return encode(decoder.message(data))

    return to_bus


def bus_topic(key: str) -> Topic[Any] | None:
    """The registered topic of a bus key, or None."""
    try:
        return TOPICS.get(split_key(key)[1])
    except AntfieldError:
        return None


def _ros2_decoder(msgtype: str, schema_data: bytes, key: str) -> BusDecoder | None:
    topic = bus_topic(key)
    if topic is None or _rc().ros2_type(topic.name) != msgtype:
        return None  # not a topic antfield wrote in this type: kept as recorded
    if schema_data.decode("utf-8", "replace").strip() != _rc().msgdef(msgtype).strip():
        return None  # another definition of the type: antfield cannot vouch for its fields
    name = topic.name

    def to_bus(data: bytes) -> bytes:
        try:
            return bytes(_rc().ros2_to_bus(name, msgtype, data))
        except ConfigError as err:
            raise MessageError(name, str(err).removeprefix(f"{name}: ")) from None

    return to_bus
