"""What a node needs from the bus (:class:`Bus`), and the handles of what it declares."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from types import TracebackType
from typing import Any, Protocol, Self, TypeVar, overload

from stack.messages import Message
from stack.messages.topics import Topic
from stack.transport.liveliness import NodeEvent
from stack.transport.samples import Sample
from stack.transport.stats import BusStats
from stack.transport.subscriptions import RawHandler, RawSubscription, SampleHandler, Subscription

M = TypeVar("M", bound=Message)


class Handle:
    """Something declared on the bus (a node token, a watch); ``close()`` undeclares it."""

    def __init__(
        self,
        what: str,
        closer: Callable[[], None],
        on_close: Callable[[Handle], None] | None = None,
    ) -> None:
        self.what = what
        self._closer: Callable[[], None] | None = closer
        self._on_close = on_close

    @property
    def closed(self) -> bool:
        return self._closer is None

    def close(self) -> None:
        closer, self._closer = self._closer, None
        if closer is not None:
            with contextlib.suppress(Exception):
                closer()
            if self._on_close is not None:
                self._on_close(self)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class NodeToken(Handle):
    """A node's liveliness token at ``antfield/<ns>/@node/<name>``."""

    def __init__(
        self,
        key: str,
        closer: Callable[[], None],
        on_close: Callable[[Handle], None] | None = None,
    ) -> None:
        super().__init__(key, closer, on_close)
        self.key = key


class Bus(Protocol):
    """What a node needs from the bus; both ZenohBus and InMemoryBus provide it."""

    namespace: str
    stats: BusStats

    def key(self, topic: str | Topic[Any]) -> str: ...
    def publish(self, topic: str | Topic[Any], msg: Message) -> None: ...
    def publish_raw(
        self, key: str, payload: bytes, encoding: str = ..., *, timestamp_ns: int | None = ...
    ) -> None: ...
    @overload
    def subscribe(
        self,
        topic: Topic[M],
        handler: SampleHandler[M] | None = ...,
        *,
        queue_size: int | None = ...,
        latched: bool | None = ...,
        wake: threading.Event | None = ...,
    ) -> Subscription[M]: ...
    @overload
    def subscribe(
        self,
        topic: str,
        handler: SampleHandler[Any] | None = ...,
        *,
        queue_size: int | None = ...,
        latched: bool | None = ...,
        wake: threading.Event | None = ...,
    ) -> Subscription[Any]: ...
    def subscribe_raw(
        self,
        key_expr: str = ...,
        handler: RawHandler | None = ...,
        *,
        queue_size: int | None = ...,
    ) -> RawSubscription: ...
    def declare_latched(self, topic: str | Topic[Any], msg: Message) -> None: ...
    @overload
    def get_latched(self, topic: Topic[M], timeout: float = ...) -> Sample[M] | None: ...
    @overload
    def get_latched(self, topic: str, timeout: float = ...) -> Sample[Any] | None: ...
    def missed(self) -> dict[str, int]: ...
    def wait(self, timeout: float | None = ...) -> bool: ...
    def run_pending(self) -> int: ...
    def advertise(self, *topics: str | Topic[Any]) -> None: ...
    def wait_for_subscribers(self, topic: str | Topic[Any], timeout: float = ...) -> bool: ...
    def declare_node(self, name: str) -> NodeToken: ...
    def watch_nodes(
        self, callback: Callable[[NodeEvent], object], *, namespace: str | None = ...
    ) -> Handle: ...
    def list_nodes(
        self, timeout: float = ..., *, namespace: str | None = ...
    ) -> list[NodeEvent]: ...
    def close(self) -> None: ...
    def __enter__(self) -> Self: ...
    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...
