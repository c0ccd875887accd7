"""What carries a bus's bytes: `ZenohTransport` (one Zenoh session per process) and
`LoopbackTransport` (in memory: the buses of one loop attached to one `Loopback` network)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import Protocol

import zenoh

log = logging.getLogger(__name__)


# -- transports ----------------------------------------------------------------------------------
# A transport moves bytes and calls back on the bus's loop; it knows nothing of messages.

Deliver = Callable[[str, bytes], None]
"""A subscriber's callback: (concrete key, payload), called on the loop."""


class Request(Protocol):
    """One query as its queryable sees it; answered once (`reply` or `reply_err`), then `finish`."""

    key: str
    payload: bytes

    def reply(self, key: str, payload: bytes) -> None: ...
    def reply_err(self, payload: bytes) -> None: ...
    def finish(self) -> None: ...


class Transport(Protocol):
    def put(self, key: str, payload: bytes) -> None: ...
    def subscribe(self, key_expr: str, deliver: Deliver) -> Callable[[], None]:
        """Call `deliver` for every publication on `key_expr`; returns the undeclare function."""
    def queryable(self, key_expr: str, on_request: Callable[[Request], None]) -> Callable[[], None]: ...
    def get(self, key: str, payload: bytes, timeout_s: float, on_reply: Callable[[bool, bytes], None],
            on_done: Callable[[], None]) -> None:
        """Send a query; `on_reply(ok, payload)` per answer, then `on_done()` once it is over."""
    def close(self) -> None: ...


class ZenohTransport:
    """Bytes over one Zenoh session; Zenoh's threads hand everything to `loop`."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop) -> None:
        self.session, self.loop = session, loop
        self._publishers: dict[str, zenoh.Publisher] = {}

    def put(self, key: str, payload: bytes) -> None:
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[key] = publisher
        publisher.put(payload)

    def subscribe(self, key_expr: str, deliver: Deliver) -> Callable[[], None]:
        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            self.loop.call_soon_threadsafe(deliver, str(sample.key_expr), sample.payload.to_bytes())

        return self.session.declare_subscriber(key_expr, on_sample).undeclare

    def queryable(self, key_expr: str, on_request: Callable[[Request], None]) -> Callable[[], None]:
        def on_query(query: zenoh.Query) -> None:  # Zenoh thread
            request = _ZenohRequest(query)
            self.loop.call_soon_threadsafe(on_request, request)

        return self.session.declare_queryable(key_expr, on_query).undeclare

    def get(self, key: str, payload: bytes, timeout_s: float, on_reply: Callable[[bool, bytes], None],
            on_done: Callable[[], None]) -> None:
        def reply(answer: zenoh.Reply) -> None:  # Zenoh thread
            if answer.ok is not None:
                self.loop.call_soon_threadsafe(on_reply, True, answer.ok.payload.to_bytes())
            else:
                self.loop.call_soon_threadsafe(on_reply, False, answer.err.payload.to_bytes())

        self.session.get(key, zenoh.handlers.Callback(reply, lambda: self.loop.call_soon_threadsafe(on_done)),
                         payload=payload, timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)

    def close(self) -> None:
        for publisher in self._publishers.values():
            publisher.undeclare()
        self.session.close()


class _ZenohRequest:
    def __init__(self, query: zenoh.Query) -> None:  # Zenoh thread: copy what the loop needs
        self._query = query
        self.key = str(query.key_expr)
        self.payload = query.payload.to_bytes() if query.payload is not None else b""

    def reply(self, key: str, payload: bytes) -> None:
        self._query.reply(key, payload)

    def reply_err(self, payload: bytes) -> None:
        self._query.reply_err(payload)

    def finish(self) -> None:
        self._query.drop()


class Loopback:
    """An in-memory network: the LoopbackTransports attached to it, all on one event loop, see
    each other's publications and queryables (no socket, no thread)."""

    def __init__(self) -> None:
        self._subscribers: list[tuple[zenoh.KeyExpr, Deliver]] = []
        self._queryables: list[tuple[zenoh.KeyExpr, Callable[[Request], None]]] = []
        self._asked: list[Deliver] = []

    def watch_queries(self, deliver: Deliver) -> None:
        """Call `deliver(key, payload)` for every query sent on this network, as it is sent (a
        recording of what robots are asked; on Zenoh a subscriber never sees queries)."""
        self._asked.append(deliver)

    @staticmethod
    def _remove(entries: list, entry: tuple) -> Callable[[], None]:
        def undeclare() -> None:
            if entry in entries:
                entries.remove(entry)
        return undeclare


class LoopbackTransport:
    def __init__(self, network: Loopback, loop: asyncio.AbstractEventLoop) -> None:
        self.network, self.loop = network, loop

    @property
    def session(self) -> zenoh.Session:
        raise AttributeError("a loopback bus has no Zenoh session (taps and recorders need the Zenoh bus)")

    def put(self, key: str, payload: bytes) -> None:
        concrete = zenoh.KeyExpr(key)
        for key_expr, deliver in list(self.network._subscribers):
            if key_expr.intersects(concrete):
                self.loop.call_soon(deliver, key, payload)

    def subscribe(self, key_expr: str, deliver: Deliver) -> Callable[[], None]:
        entry = (zenoh.KeyExpr(key_expr), deliver)
        self.network._subscribers.append(entry)
        return Loopback._remove(self.network._subscribers, entry)

    def queryable(self, key_expr: str, on_request: Callable[[Request], None]) -> Callable[[], None]:
        entry = (zenoh.KeyExpr(key_expr), on_request)
        self.network._queryables.append(entry)
        return Loopback._remove(self.network._queryables, entry)

    def get(self, key: str, payload: bytes, timeout_s: float, on_reply: Callable[[bool, bytes], None],
            on_done: Callable[[], None]) -> None:
        for deliver in self.network._asked:
            deliver(key, payload)
        asked = zenoh.KeyExpr(key)
        targets = [handler for key_expr, handler in self.network._queryables if key_expr.intersects(asked)]
        if not targets:
            self.loop.call_soon(on_done)
            return
        query = _LoopbackQuery(len(targets), on_reply, on_done)
        self.loop.call_later(timeout_s, query.expire)
        for handler in targets:
            self.loop.call_soon(handler, _LoopbackRequest(key, payload, query))

    def close(self) -> None:
        pass


class _LoopbackQuery:
    """One outstanding loopback query: done when every queryable has finished, or on timeout."""

    def __init__(self, pending: int, on_reply: Callable[[bool, bytes], None], on_done: Callable[[], None]) -> None:
        self.pending, self.on_reply, self.on_done, self.over = pending, on_reply, on_done, False

    def answer(self, ok: bool, payload: bytes) -> None:
        if not self.over:
            self.on_reply(ok, payload)

    def finished(self) -> None:
        self.pending -= 1
        if self.pending == 0:
            self.expire()

    def expire(self) -> None:
        if not self.over:
            self.over = True
            self.on_done()


class _LoopbackRequest:
    def __init__(self, key: str, payload: bytes, query: _LoopbackQuery) -> None:
        self.key, self.payload, self._query = key, payload, query

    def reply(self, key: str, payload: bytes) -> None:
        self._query.answer(True, payload)

    def reply_err(self, payload: bytes) -> None:
        self._query.answer(False, payload)

    def finish(self) -> None:
        self._query.finished()
