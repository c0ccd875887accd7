"""What a subscriber receives: `Received(key, message)`, through a `Subscription` (newest frame per
key, or a bounded FIFO), decoded and validated on the loop."""

from __future__ import annotations

import asyncio
import logging
from collections import OrderedDict, deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from lgr_common import wire
from lgr_common.errors import ContractError
from lgr_common.messages.base import Message
from lgr_common.metrics import Counters

from lgr_common.bus.transports import Transport

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)


@dataclass(frozen=True)
class Received(Generic[M]):
    key: str
    message: M


class BusClosed(Exception):
    """The bus was closed while a consumer waited."""


class Subscription(Generic[M]):
    """Messages of one key expression, validated on the loop.

    `latest=True` keeps only the newest frame per concrete key: a consumer that falls behind
    skips stale frames (counted as `bus_dropped_stale`) instead of queueing them. Otherwise a
    FIFO of `capacity` frames drops its oldest when full (`bus_dropped_full`)."""

    def __init__(self, transport: Transport, counters: Counters, key_expr: str, model: type[M], latest: bool,
                 capacity: int) -> None:
        self.key_expr, self.model, self.latest = key_expr, model, latest
        self._counters = counters
        self._pending: OrderedDict[str, bytes] = OrderedDict()
        self._queue: deque[tuple[str, bytes]] = deque(maxlen=capacity)
        self._ready = asyncio.Event()
        self._closed = False
        self._undeclare = transport.subscribe(key_expr, self._push)

    def _push(self, key: str, payload: bytes) -> None:
        if self._closed:
            return
        if self.latest:
            if key in self._pending:
                self._counters.inc("bus_dropped_stale", key_expr=self.key_expr)
            self._pending[key] = payload
            self._pending.move_to_end(key)
        else:
            if len(self._queue) == self._queue.maxlen:
                self._counters.inc("bus_dropped_full", key_expr=self.key_expr)
            self._queue.append((key, payload))
        self._ready.set()

    def _pop(self) -> tuple[str, bytes] | None:
        if self.latest and self._pending:
            return self._pending.popitem(last=False)
        if not self.latest and self._queue:
            return self._queue.popleft()
        return None

    async def get(self) -> Received[M]:
        """The next valid message; invalid ones are dropped and counted on the way."""
        while True:
            item = self._pop()
            if item is None:
                if self._closed:
                    raise BusClosed(self.key_expr)
                self._ready.clear()
                await self._ready.wait()
                continue
            key, payload = item
            try:
                message = wire.decode(self.model, payload)
            except ContractError as exc:
                self._counters.inc("bus_invalid", key_expr=self.key_expr)
                log.warning("dropped invalid message on %s: %s", key, exc)
                continue
            self._counters.inc("bus_received", key_expr=self.key_expr)
            return Received(key, message)

    def __aiter__(self) -> Subscription[M]:
        return self

    async def __anext__(self) -> Received[M]:
        try:
            return await self.get()
        except BusClosed:
            raise StopAsyncIteration from None

    async def serve(self, handler: Callable[[Received[M]], Awaitable[None]]) -> None:
        """Run `handler` on every message until the bus closes; a failing handler is logged and
        counted (`handler_errors`), and the next message is served."""
        async for received in self:
            try:
                await handler(received)
            except asyncio.CancelledError:
                raise
            except Exception:
                self._counters.inc("handler_errors", key_expr=self.key_expr)
                log.exception("handler failed on %s", received.key)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._ready.set()
            try:
                self._undeclare()
            except Exception:  # the session may already be closed
                pass
