"""What ``bus.subscribe`` and ``bus.subscribe_raw`` return: read them (queue mode), or
let the bus feed their handler (callback or direct mode)."""

from __future__ import annotations

import threading
import time
from typing import Generic, TypeVar

from stack.messages import Message
from stack.messages.topics import Topic
from stack.transport.dispatch import Handler
from stack.transport.inbox import Inbox, InboxContext
from stack.transport.samples import Decoder, RawSample, Sample

M = TypeVar("M", bound=Message)

SampleHandler = Handler[Sample[M]]
RawHandler = Handler[RawSample]


class Subscription(Inbox[Sample[M]], Generic[M]):
    """A typed subscription. Read it with ``get``/``latest``/``drain`` (queue mode), or let
    the bus call its handler (callback mode). Payloads are decoded by the reader."""

    def __init__(
        self,
        ctx: InboxContext,
        topic: Topic[M],
        key: str,
        maxlen: int,
        decoder: Decoder,
        handler: SampleHandler[M] | None = None,
        wake: threading.Event | None = None,
    ) -> None:
        super().__init__(ctx, topic.name, key, maxlen, handler, wake)
        self.topic = topic
        self._decoder = decoder

    def admit(self, key: str, size: int) -> bool:
        """A payload over the topic's ``max_payload_bytes`` is counted as received and
        ``too_large`` and never copied or queued."""
        if size <= self.topic.max_payload_bytes:
            return True
        if not self._closed:
            self._stats.add(self.stats_name, "received")
            self._decoder.too_large(self.topic, key, size)
        return False

    def prepare(self, raw: RawSample) -> Sample[M] | None:
        return self._decoder.decode(self.topic, raw)

    def get(self, timeout: float | None = None) -> Sample[M] | None:
        """The next valid sample, waiting up to ``timeout`` s (None: until one comes or the
        subscription closes). Invalid payloads on the way are counted and skipped."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while (raw := self._pop_wait(deadline)) is not None:
            sample = self.prepare(raw)
            if sample is not None:
                return sample
        return None

    def poll(self) -> Sample[M] | None:
        """The next valid sample, or None at once."""
        return self.get(timeout=0.0)

    def latest(self, timeout: float = 0.0) -> Sample[M] | None:
        """The newest valid sample, skipping older unread ones (for a control loop that only
        needs the current scan or pose); waits up to ``timeout`` s if none is waiting."""
        if timeout > 0.0:
            self.wait(timeout)
        raws = self._take_all()
        for i in range(len(raws) - 1, -1, -1):
            sample = self.prepare(raws[i])
            if sample is not None:
                if i:
                    self._stats.add(self.stats_name, "superseded", i)
                return sample
        return None

    def drain(self) -> list[Sample[M]]:
        """Every waiting valid sample, oldest first."""
        out: list[Sample[M]] = []
        while (raw := self._pop()) is not None:
            sample = self.prepare(raw)
            if sample is not None:
                out.append(sample)
        return out


class RawSubscription(Inbox[RawSample]):
    """Undecoded samples of a key expression (the recorder's ``antfield/**``)."""

    def __init__(
        self, ctx: InboxContext, key_expr: str, maxlen: int, handler: RawHandler | None = None
    ) -> None:
        super().__init__(ctx, f"raw:{key_expr}", key_expr, maxlen, handler)

    def prepare(self, raw: RawSample) -> RawSample:
        return raw

    def get(self, timeout: float | None = None) -> RawSample | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        return self._pop_wait(deadline)

    def poll(self) -> RawSample | None:
        return self._pop()

    def drain(self) -> list[RawSample]:
        return self._take_all()
