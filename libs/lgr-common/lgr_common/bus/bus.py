"""`Bus`: typed, validated, counted messaging over a transport (the package docstring)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from typing import TypeVar

import zenoh

from lgr_common import wire
from lgr_common.bus.config import open_session
from lgr_common.bus.subscription import Received, Subscription
from lgr_common.bus.transports import Loopback, LoopbackTransport, Request, Transport, ZenohTransport
from lgr_common.errors import ContractError, ErrorCode, ErrorInfo, LgrError, QueryTimeout, RemoteError
from lgr_common.messages.base import Message
from lgr_common.metrics import Counters
from lgr_common.settings import LgrSettings

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Message)


class Bus:
    """Typed, validated, counted messaging over a `Transport` (module docstring)."""

    def __init__(self, transport: Transport, loop: asyncio.AbstractEventLoop, counters: Counters | None = None) -> None:
        self.transport = transport
        self.loop = loop
        self.counters = counters or Counters()
        self._subscriptions: list[Subscription] = []
        self._undeclare: list[Callable[[], None]] = []
        self._tasks: set[asyncio.Task] = set()
        self._closed = False

    @classmethod
    def open(cls, settings: LgrSettings, service: str | None = None, counters: Counters | None = None,
             mode: str | None = None) -> Bus:
        """Open a Zenoh session from settings (`mode` overrides `LGR_ZENOH_MODE`, for `lgr
        router`); call from inside the running loop.

        A service's default local port already taken (a second ranker API on this host) is not an
        error: it listens on a free port and connects to all five local ports, and Zenoh's gossip
        tells the other peers where it is. An explicit `LGR_ZENOH_LISTEN` that cannot be bound
        raises SettingsError."""
        loop = asyncio.get_running_loop()
        return cls(ZenohTransport(open_session(settings, service, mode), loop), loop, counters)

    @property
    def session(self) -> zenoh.Session:
        """The Zenoh session, for Zenoh-only tools (taps, recorders, the router's admin space)."""
        return self.transport.session  # type: ignore[attr-defined]

    # -- publish -------------------------------------------------------------------------------
    def publish(self, key: str, message: Message) -> None:
        self.publish_bytes(key, wire.encode(message))

    def publish_bytes(self, key: str, payload: bytes) -> None:
        self.transport.put(key, payload)
        self.counters.inc("bus_published", key=key)

    # -- subscribe -----------------------------------------------------------------------------
    def subscribe(self, key_expr: str, model: type[M], *, latest: bool = True, capacity: int = 256) -> Subscription[M]:
        subscription = Subscription(self.transport, self.counters, key_expr, model, latest, capacity)
        self._subscriptions.append(subscription)
        return subscription

    def watch(self, key_expr: str, model: type[M], callback: Callable[[Received[M]], None]) -> None:
        """Call `callback(received)` on the loop for every valid message on `key_expr` as it is
        delivered, in delivery order, with no queue and no task between (an observer that must
        have seen a publication before the publisher's next answer is read: on a LoopbackBus a
        publication is delivered before any reply sent after it). Invalid messages are dropped
        and counted as on a subscription; a failing callback is logged and counted."""

        def deliver(key: str, payload: bytes) -> None:
            try:
                message = wire.decode(model, payload)
            except ContractError as exc:
                self.counters.inc("bus_invalid", key_expr=key_expr)
                log.warning("dropped invalid message on %s: %s", key, exc)
                return
            self.counters.inc("bus_received", key_expr=key_expr)
            try:
                callback(Received(key, message))
            except Exception:
                self.counters.inc("handler_errors", key_expr=key_expr)
                log.exception("watcher failed on %s", key)

        self._undeclare.append(self.transport.subscribe(key_expr, deliver))

    # -- queryables ----------------------------------------------------------------------------
    def queryable(self, key_expr: str, model: type[M], handler: Callable[[M, str], Awaitable[Message]]) -> None:
        """Answer queries on `key_expr` with `await handler(request, key)`. An invalid request
        or a failing handler is answered with an ErrorInfo (never left hanging)."""

        def on_request(request: Request) -> None:  # on the loop
            self._spawn(self._answer(request, key_expr, model, handler))

        self._undeclare.append(self.transport.queryable(key_expr, on_request))

    def _spawn(self, coroutine: Awaitable[None]) -> None:
        task = asyncio.ensure_future(coroutine)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _answer(self, request: Request, key_expr: str, model: type[M],
                      handler: Callable[[M, str], Awaitable[Message]]) -> None:
        key = request.key
        try:
            try:
                message = wire.decode(model, request.payload)
            except ContractError as exc:
                self.counters.inc("bus_invalid", key_expr=key_expr)
                log.warning("rejected invalid query on %s: %s", key, exc)
                request.reply_err(exc.info().model_dump_json().encode())
                return
            self.counters.inc("bus_queries", key_expr=key_expr)
            try:
                response = await handler(message, key)
            except LgrError as exc:
                self.counters.inc("bus_query_errors", key_expr=key_expr)
                request.reply_err(exc.info().model_dump_json().encode())
            except Exception as exc:
                self.counters.inc("bus_query_errors", key_expr=key_expr)
                log.exception("query handler failed on %s", key)
                info = ErrorInfo(code=ErrorCode.INTERNAL, message=f"{type(exc).__name__}: {exc}")
                request.reply_err(info.model_dump_json().encode())
            else:
                request.reply(key, wire.encode(response))
        finally:
            request.finish()

    async def query(self, key: str, request: Message, response_model: type[R], timeout_s: float = 5.0) -> R:
        """Send `request` to the queryable on `key`; the first answer wins. Raises QueryTimeout
        when nobody answers in time, RemoteError when the peer answers with an error."""
        future: asyncio.Future = self.loop.create_future()

        def settle(kind: str, payload: bytes) -> None:
            if not future.done():
                future.set_result((kind, payload))

        self.transport.get(key, wire.encode(request), timeout_s,
                           lambda ok, payload: settle("ok" if ok else "err", payload), lambda: settle("none", b""))
        try:
            kind, payload = await asyncio.wait_for(future, timeout_s + 1.0)
        except asyncio.TimeoutError:
            kind, payload = "none", b""
        if kind == "ok":
            return wire.decode(response_model, payload)
        if kind == "err":
            try:
                info = ErrorInfo.model_validate_json(payload)
            except ValueError:
                info = ErrorInfo(code=ErrorCode.TRANSPORT, message=payload.decode(errors="replace"))
            raise RemoteError(info, key)
        raise QueryTimeout(f"no answer on {key} within {timeout_s:g} s", key=key)

    # -- lifetime ------------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for subscription in self._subscriptions:
            subscription.close()
        for task in list(self._tasks):
            task.cancel()
        for undeclare in self._undeclare:
            undeclare()
        self.transport.close()

    async def __aenter__(self) -> Bus:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()


class LoopbackBus(Bus):
    """A Bus on an in-memory `Loopback` network (module docstring); call inside the running loop.
    Buses given the same network talk to each other; each has its own counters, as a service's
    Zenoh bus does."""

    def __init__(self, network: Loopback, counters: Counters | None = None) -> None:
        loop = asyncio.get_running_loop()
        super().__init__(LoopbackTransport(network, loop), loop, counters)
