"""Foxglove-typed messages as protobuf: foxglove-sdk's schemas and encoder, and back.

The bus carries the models of :mod:`stack.messages.foxglove` as JSON. Recordings and the
live view write them as protobuf instead (``docs/recording.md`` says why): JSON has no
infinity, so a beam with no return can only be ``null``, which Foxglove's JSON schema
forbids, while a protobuf ``double`` holds +inf, which Foxglove leaves undrawn.

- :func:`encode_proto`: a model to the bytes of foxglove-sdk's message class of the same
  name (``foxglove.messages.LaserScan``, ...), encoded by the SDK.
- :func:`proto_schema`: the schema the SDK ships for it: name, encoding ``protobuf`` and
  a serialized ``google.protobuf.FileDescriptorSet``, what an MCAP schema record holds
  (MCAP's well-known ``protobuf`` schema encoding).
- :class:`ProtoDecoder`: bytes back to the model, parsed by google.protobuf against a
  FileDescriptorSet (the one a recording carries, not the SDK's classes), so replay
  publishes the bus's JSON again.

The field names of the models are Foxglove's own, so one walk over a model's fields does
both directions. Two types differ: ``time`` and ``duration`` are protobuf's
``google.protobuf.Timestamp`` and ``Duration`` (``seconds``, ``nanos``), and the enums
are the SDK's enum classes, matched by value.
"""

from __future__ import annotations

import enum
import typing
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import foxglove.messages as fm
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import DecodeError
from google.protobuf.message import Message as ProtoMessage
from pydantic import ValidationError

from stack.messages import Message
from stack.messages import foxglove as fg
from stack.messages.topics import MessageError, summarize_validation_error

SCHEMA_ENCODING = "protobuf"
"""MCAP's schema encoding for a serialized FileDescriptorSet (MCAP well-known encodings)."""
MESSAGE_ENCODING = "protobuf"

MODELS: dict[str, type[Message]] = {m.SCHEMA_NAME: m for m in fg.FOXGLOVE_MODELS}
"""Schema name -> model, for the Foxglove-typed messages that have a protobuf form."""

_SDK_NAMES: dict[type[Message], str] = {fg.Time: "Timestamp", fg.Duration: "Duration"}
_SDK_ENUMS: dict[type[enum.IntEnum], Any] = {
    fg.NumericType: fm.PackedElementFieldNumericType,
    fg.LineType: fm.LinePrimitiveLineType,
    fg.LogLevel: fm.LogLevel,
    fg.SceneEntityDeletionType: fm.SceneEntityDeletionType,
}

_SCALAR, _MSG, _MSGS, _LIST, _ENUM = range(5)


@dataclass(frozen=True)
class _Plan:
    """How one model class maps onto its SDK class: (field, kind, model or enum) per field."""

    sdk: Any
    fields: tuple[tuple[str, int, Any], ...]
    is_time: bool


def _kind(annotation: Any) -> tuple[int, Any]:
    if isinstance(annotation, type) and issubclass(annotation, Message):
        return _MSG, annotation
    if isinstance(annotation, type) and issubclass(annotation, enum.IntEnum):
        return _ENUM, {m.value: m for m in _sdk_enum_members(annotation)}
    if typing.get_origin(annotation) is tuple:
        item = typing.get_args(annotation)[0]
        if isinstance(item, type) and issubclass(item, Message):
            return _MSGS, item
        return _LIST, None
    return _SCALAR, None


def _sdk_enum_members(ours: type[enum.IntEnum]) -> list[Any]:
    sdk = _SDK_ENUMS[ours]
    members = [getattr(sdk, n) for n in dir(sdk) if not n.startswith("_")]
    return [m for m in members if isinstance(m, sdk)]


_PLANS: dict[type[Message], _Plan] = {}


def _plan(model: type[Message]) -> _Plan:
    plan = _PLANS.get(model)
    if plan is None:
        sdk = getattr(fm, _SDK_NAMES.get(model, model.__name__))
        fields = tuple((name, *_kind(info.annotation))
                       for name, info in model.model_fields.items())
        plan = _PLANS[model] = _Plan(sdk, fields, model in _SDK_NAMES)
    return plan


def _to_sdk(msg: Message) -> Any:
    plan = _PLANS.get(type(msg)) or _plan(type(msg))
    values = msg.__dict__  # pydantic keeps a model's field values here
    if plan.is_time:
        return plan.sdk(values["sec"], values["nsec"])
    kwargs: dict[str, Any] = {}
    for name, kind, sub in plan.fields:
        value = values[name]
        if kind == _SCALAR:
            kwargs[name] = value
        elif kind == _MSG:
            kwargs[name] = _to_sdk(value)
        elif kind == _MSGS:
            kwargs[name] = [_to_sdk(v) for v in value]
        elif kind == _LIST:
            kwargs[name] = list(value)
        else:
            kwargs[name] = sub[int(value)]
    return plan.sdk(**kwargs)


def _to_pb_fields(msg: Message) -> Any:
    """The model as keyword arguments of google.protobuf's class for its type."""
    plan = _PLANS.get(type(msg)) or _plan(type(msg))
    values = msg.__dict__
    if plan.is_time:
        return {"seconds": values["sec"], "nanos": values["nsec"]}
    out: dict[str, Any] = {}
    for name, kind, _ in plan.fields:
        value = values[name]
        if kind == _MSG:
            out[name] = _to_pb_fields(value)
        elif kind == _MSGS:
            out[name] = [_to_pb_fields(v) for v in value]
        elif kind == _ENUM:
            out[name] = int(value)
        else:
            out[name] = value
    return out


def encode_proto(msg: Message, payload: bytes | None = None) -> bytes:
    """The protobuf bytes of a Foxglove-typed model, encoded by foxglove-sdk.

    One exception: the SDK leaves out a float field equal to its default, 0, as proto3
    allows, so a negative zero would come back as ``0.0``; a message holding one is
    encoded by google.protobuf from the same schema, which writes it (the bytes are
    otherwise the same). ``payload``, the message's bus JSON when at hand, tells which
    cheaply: without ``-0.0`` in it there is no negative zero. MessageError for a value
    protobuf cannot hold (an integer past its field's width)."""
    name = msg.SCHEMA_NAME
    if name not in MODELS:
        raise MessageError(name or type(msg).__name__, "has no Foxglove protobuf schema")
    text = payload if payload is not None else msg.model_dump_json().encode()
    try:
        if b"-0.0" in text:
            return bytes(_pb_class(name)(**_to_pb_fields(msg)).SerializeToString())
        return bytes(_to_sdk(msg).encode())
    except (OverflowError, TypeError, ValueError) as err:
        raise MessageError(name, f"cannot be written as protobuf: {err}") from None


@cache
def _pb_class(schema_name: str) -> type[ProtoMessage]:
    return message_class(schema_name, proto_schema(schema_name).data)


@dataclass(frozen=True)
class ProtoSchema:
    """An MCAP schema record's fields for one Foxglove type."""

    name: str
    encoding: str
    data: bytes


@cache
def proto_schema(schema_name: str) -> ProtoSchema:
    """foxglove-sdk's schema of ``schema_name`` (``foxglove.LaserScan``): a serialized
    FileDescriptorSet holding the type and everything it imports."""
    model = MODELS.get(schema_name)
    if model is None:
        raise MessageError(schema_name, f"has no Foxglove protobuf schema; known: "
                                        f"{', '.join(sorted(MODELS))}")
    schema = _plan(model).sdk.get_schema()
    return ProtoSchema(str(schema.name), str(schema.encoding), bytes(schema.data))


def message_class(schema_name: str, descriptor_set: bytes) -> type[ProtoMessage]:
    """The protobuf message class of ``schema_name`` built by google.protobuf from a
    serialized FileDescriptorSet (its own pool: files of several sets never clash)."""
    try:
        files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
        pool = descriptor_pool.DescriptorPool()
        for f in files.file:
            pool.Add(f)
        cls: type[ProtoMessage] = message_factory.GetMessageClass(
            pool.FindMessageTypeByName(schema_name))
        return cls
    except (DecodeError, KeyError, TypeError, ValueError) as err:
        raise MessageError(schema_name, f"schema is not a FileDescriptorSet holding the "
                                        f"type: {err}") from None


def _to_dict(model: type[Message], pb: Any) -> Any:
    plan = _PLANS.get(model) or _plan(model)
    if plan.is_time:
        return {"sec": pb.seconds, "nsec": pb.nanos}
    out: dict[str, Any] = {}
    for name, kind, sub in plan.fields:
        value = getattr(pb, name)
        if kind == _MSG:
            out[name] = _to_dict(sub, value)
        elif kind == _MSGS:
            out[name] = [_to_dict(sub, v) for v in value]
        elif kind == _LIST:
            out[name] = list(value)
        else:
            out[name] = value
    return out


class ProtoDecoder:
    """Protobuf bytes of one Foxglove type -> its model, against a FileDescriptorSet."""

    def __init__(self, schema_name: str, descriptor_set: bytes) -> None:
        model = MODELS.get(schema_name)
        if model is None:
            raise MessageError(schema_name, f"is not a Foxglove type antfield reads; known: "
                                            f"{', '.join(sorted(MODELS))}")
        self.schema_name = schema_name
        self.model = model
        self._parse: Callable[[bytes], Any] = message_class(schema_name, descriptor_set).FromString

    def message(self, data: bytes) -> Message:
        """The model the bytes hold; MessageError if they do not parse or validate."""
        try:
            pb = self._parse(data)
        except DecodeError as err:
            raise MessageError(self.schema_name, f"undecodable protobuf: {err}") from None
        try:
            return self.model.model_validate(_to_dict(self.model, pb))
        except ValidationError as err:
            raise MessageError(
                self.schema_name, f"invalid ({summarize_validation_error(err)})"
            ) from None
        except (AttributeError, TypeError) as err:  # a schema of that name, other fields
            raise MessageError(self.schema_name, f"the schema's type does not have antfield's "
                                                 f"fields: {err}") from None
