"""Typed messages of the process graph (rosbags' ``interfaces``: small immutable shared types).

Every message is a frozen pydantic model that refuses unknown fields. Two families:

- :mod:`stack.messages.foxglove`: exactly the JSON shape and name of Foxglove's
  well-known schemas (``foxglove.Grid``, ``foxglove.LaserScan``, ...), so Foxglove
  draws live data and recordings without conversion. They carry ``timestamp``
  ``{sec, nsec}`` and expose ``stamp_ns``.
- :mod:`stack.messages.antfield`: antfield's own models, each with ``stamp_ns`` and
  ``frame_id``, described by their pydantic JSON schema.

:mod:`stack.messages.topics` is the one registry of topic names, key expressions,
models, schema names and quality of service; :mod:`stack.messages.convert` turns
messages into the pure navigation types and back.

This module holds only the shared base class and field types, so the submodules can
import it without cycles.
"""

from __future__ import annotations

import base64
import binascii
from typing import Annotated, Any, ClassVar

from pydantic import BaseModel, BeforeValidator, ConfigDict, PlainSerializer, WithJsonSchema


class Message(BaseModel):
    """Base of every bus message: frozen, unknown fields refused, JSON-safe floats.

    ``SCHEMA_NAME`` is the schema name carried in the Zenoh encoding and written to
    MCAP (``foxglove.LaserScan``, ``antfield.Odometry``). Non-finite floats are written
    as JSON ``null`` (JSON has no infinity); fields that allow it read ``null`` back
    as infinity. Every concrete message has a ``stamp_ns`` (a field for antfield's own
    models, a property over ``timestamp`` for Foxglove's): the time it describes, in
    integer nanoseconds.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", ser_json_inf_nan="null")

    SCHEMA_NAME: ClassVar[str] = ""


def _b64_in(value: Any) -> Any:
    if isinstance(value, str):
        try:
            return base64.b64decode(value, validate=True)
        except (binascii.Error, ValueError) as err:
            raise ValueError(f"not standard base64: {err}") from err
    if isinstance(value, bytearray | memoryview):
        return bytes(value)
    return value


def _b64_out(value: bytes) -> str:
    return base64.b64encode(value).decode("ascii")


Base64Bytes = Annotated[
    bytes,
    BeforeValidator(_b64_in),
    PlainSerializer(_b64_out, return_type=str, when_used="json"),
    WithJsonSchema({"type": "string", "contentEncoding": "base64"}),
]
"""Raw bytes in Python, standard (RFC 4648, not URL-safe) base64 text in JSON, as
Foxglove expects for ``Grid.data``."""


def _none_is_inf(value: Any) -> Any:
    return float("inf") if value is None else value


RangeFloat = Annotated[float, BeforeValidator(_none_is_inf)]
"""A float that reads JSON ``null`` as +infinity (a beam with no return)."""
