"""The bus: one validated, framed message layer over a transport.

`Bus` is the one place where messages are encoded, decoded, validated and counted; what carries
the bytes is a `Transport`, and there are two:

- `ZenohTransport`, the one services use: one Zenoh session per process. Zenoh's Python API is
  synchronous and runs callbacks on its own threads; every callback only copies the payload
  and hands it to the loop with `call_soon_threadsafe`.
- `LoopbackTransport`, in memory: the buses of one event loop attached to one `Loopback` see each
  other, with no socket. Delivery is deterministic FIFO (every publication reaches the matching
  subscribers in the order they subscribed, on the next turns of the loop); key expressions
  match as Zenoh's do (Zenoh's own `KeyExpr.intersects`). `LoopbackBus(network)` is a Bus on it.

Either way decoding, validation and handlers run on the loop, and a message that fails
validation is dropped, counted (`bus_invalid`) and logged with its key, and the subscriber keeps
going: the same code path for both transports (tests/common/test_bus.py runs every case on each).

    bus = Bus.open(settings, service="mapper", counters=counters)   # inside a running loop
    views = bus.subscribe(keys.views(), ViewsMessage)                # newest frame per key
    async for received in views: ...                                 # Received(key, message)
    bus.publish(keys.map_state(robot), map_state)
    bus.queryable(keys.mapper("snapshot"), SnapshotQuery, handler)   # async handler(req, key)
    result = await bus.query(keys.sim("reset", robot), command, ResetResult, timeout_s=30)

    bus.watch(keys.pose(), PoseMessage, callback)                    # callback(Received) at delivery

    network = Loopback()                                             # in one process, no sockets
    mapper_bus, navigator_bus = LoopbackBus(network), LoopbackBus(network)
    network.watch_queries(deliver)                                   # deliver(key, payload) per query
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections import OrderedDict, deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import zenoh

from lgr_common import security, wire
from lgr_common.errors import ContractError, ErrorCode, ErrorInfo, LgrError, QueryTimeout, RemoteError, SettingsError
from lgr_common.messages.base import Message
from lgr_common.metrics import Counters
from lgr_common.settings import LgrSettings

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Message)


def zenoh_config(settings: LgrSettings, service: str | None = None, mode: str | None = None) -> zenoh.Config:
    """Peer (or client, or router) mode on explicit endpoints, multicast scouting off unless
    asked, with the TLS, authentication and access control the settings ask for
    (`lgr_common.security`; a SettingError names what is wrong)."""
    listen, connect = _endpoints(settings, service, mode)
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode or settings.zenoh_mode))
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.zenoh_multicast))
    if mode == "router":  # its admin space lists the open sessions (access control keeps clients out)
        config.insert_json5("adminspace/enabled", "true")
    security.apply(config, settings, listen, connect)
    return config


def _endpoints(settings: LgrSettings, service: str | None, mode: str | None) -> tuple[list[str], list[str]]:
    if mode == "router":  # a router listens where it is told and joins only the routers it is told
        return list(settings.zenoh_listen), list(settings.zenoh_connect)
    return settings.zenoh_endpoints(service)


def open_session(settings: LgrSettings, service: str | None = None, mode: str | None = None) -> zenoh.Session:
    """`zenoh.open` of `zenoh_config`; a session the router refuses raises a SettingError that
    names the setting to fix (Zenoh itself only says "Unable to connect")."""
    config = zenoh_config(settings, service, mode)
    listen, connect = _endpoints(settings, service, mode)
    log.info("zenoh: %s", security.posture(settings, listen, connect))
    exposed = security.exposed(settings, listen)
    if exposed:
        log.warning("zenoh: listening on %s without TLS or authentication: anyone who reaches it can command "
                    "the robot (see `lgr certs`)", ", ".join(exposed))
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        if "listener" in str(exc).lower():
            return _open_beside(settings, service, exc)
        if "Unable to connect" in str(exc) and security.is_secure(settings):
            raise security.explain_refusal(settings, connect, exc) from None
        raise


def _open_beside(settings: LgrSettings, service: str | None, exc: zenoh.ZError) -> zenoh.Session:
    reason = str(exc).split(" at /")[0]
    listen, _ = settings.zenoh_endpoints(service)
    if settings.zenoh_listen:
        raise SettingsError([f"LGR_ZENOH_LISTEN={','.join(listen)!r}: cannot listen there ({reason}); "
                             "accepted values: free endpoints, or unset for the local defaults"]) from None
    beside = settings.beside_endpoints(service)
    log.info("%s: %s is taken (another %s on this host?): listening on a free port instead, connected to %s",
             service, ",".join(listen), service, ",".join(beside.zenoh_connect))
    try:
        return zenoh.open(zenoh_config(beside, service))
    except zenoh.ZError as again:
        raise SettingsError([f"LGR_ZENOH_BASE_PORT={settings.zenoh_base_port}: no local Zenoh listener could be "
                             f"opened ({str(again).split(' at /')[0]}); accepted values: a base port whose next "
                             "five ports are free, or LGR_ZENOH_LISTEN"]) from None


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


# -- the bus -------------------------------------------------------------------------------------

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

    def __init__(self, bus: Bus, key_expr: str, model: type[M], latest: bool, capacity: int) -> None:
        self.key_expr, self.model, self.latest = key_expr, model, latest
        self._counters = bus.counters
        self._pending: OrderedDict[str, bytes] = OrderedDict()
        self._queue: deque[tuple[str, bytes]] = deque(maxlen=capacity)
        self._ready = asyncio.Event()
        self._closed = False
        self._undeclare = bus.transport.subscribe(key_expr, self._push)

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
        subscription = Subscription(self, key_expr, model, latest, capacity)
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
