"""The Zenoh adapter: one session per process, bound to an asyncio loop.

Zenoh's Python API is synchronous and runs callbacks on its own threads. Every callback here
only copies the payload and hands it to the loop with `call_soon_threadsafe`; decoding,
validation and handlers run on the loop. Every message is validated on receipt; one that fails
is dropped, counted (`bus_invalid`) and logged with its key, and the subscriber keeps going.

    bus = Bus.open(settings, service="mapper", counters=counters)   # inside a running loop
    views = bus.subscribe(keys.views(), ViewsMessage)                # newest frame per key
    async for received in views: ...                                 # Received(key, message)
    bus.publish(keys.map_state(robot), map_state)
    bus.queryable(keys.mapper("snapshot"), SnapshotQuery, handler)   # async handler(req, key)
    result = await bus.query(keys.sim("reset", robot), command, ResetResult, timeout_s=30)
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections import OrderedDict, deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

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
        self._bus = bus
        self._counters = bus.counters
        self._pending: OrderedDict[str, bytes] = OrderedDict()
        self._queue: deque[tuple[str, bytes]] = deque(maxlen=capacity)
        self._ready = asyncio.Event()
        self._closed = False
        self._subscriber = bus.session.declare_subscriber(key_expr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:  # Zenoh thread
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        self._bus.loop.call_soon_threadsafe(self._push, key, payload)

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
                self._subscriber.undeclare()
            except Exception:  # the session may already be closed
                pass


class Bus:
    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop, counters: Counters | None = None) -> None:
        self.session = session
        self.loop = loop
        self.counters = counters or Counters()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscriptions: list[Subscription] = []
        self._queryables: list[zenoh.Queryable] = []
        self._tasks: set[asyncio.Task] = set()
        self._closed = False

    @classmethod
    def open(cls, settings: LgrSettings, service: str | None = None, counters: Counters | None = None,
             mode: str | None = None) -> Bus:
        """Open a session from settings (`mode` overrides `LGR_ZENOH_MODE`, for `lgr router`);
        call from inside the running loop.

        A service's default local port already taken (a second ranker API on this host) is not an
        error: it listens on a free port and connects to all five local ports, and Zenoh's gossip
        tells the other peers where it is. An explicit `LGR_ZENOH_LISTEN` that cannot be bound
        raises SettingsError."""
        session = open_session(settings, service, mode)
        return cls(session, asyncio.get_running_loop(), counters)

    # -- publish -------------------------------------------------------------------------------
    def publish(self, key: str, message: Message) -> None:
        self.publish_bytes(key, wire.encode(message))

    def publish_bytes(self, key: str, payload: bytes) -> None:
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[key] = publisher
        publisher.put(payload)
        self.counters.inc("bus_published", key=key)

    # -- subscribe -----------------------------------------------------------------------------
    def subscribe(self, key_expr: str, model: type[M], *, latest: bool = True, capacity: int = 256) -> Subscription[M]:
        subscription = Subscription(self, key_expr, model, latest, capacity)
        self._subscriptions.append(subscription)
        return subscription

    # -- queryables ----------------------------------------------------------------------------
    def queryable(self, key_expr: str, model: type[M], handler: Callable[[M, str], Awaitable[Message]]) -> None:
        """Answer queries on `key_expr` with `await handler(request, key)`. An invalid request
        or a failing handler is answered with an ErrorInfo (never left hanging)."""

        def on_query(query: zenoh.Query) -> None:  # Zenoh thread
            payload = query.payload.to_bytes() if query.payload is not None else b""
            self.loop.call_soon_threadsafe(self._spawn, self._answer(query, key_expr, model, handler, payload))

        self._queryables.append(self.session.declare_queryable(key_expr, on_query))

    def _spawn(self, coroutine: Awaitable[None]) -> None:
        task = asyncio.ensure_future(coroutine)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _answer(self, query: zenoh.Query, key_expr: str, model: type[M],
                      handler: Callable[[M, str], Awaitable[Message]], payload: bytes) -> None:
        key = str(query.key_expr)
        try:
            try:
                request = wire.decode(model, payload)
            except ContractError as exc:
                self.counters.inc("bus_invalid", key_expr=key_expr)
                log.warning("rejected invalid query on %s: %s", key, exc)
                query.reply_err(exc.info().model_dump_json().encode())
                return
            self.counters.inc("bus_queries", key_expr=key_expr)
            try:
                response = await handler(request, key)
            except LgrError as exc:
                self.counters.inc("bus_query_errors", key_expr=key_expr)
                query.reply_err(exc.info().model_dump_json().encode())
            except Exception as exc:
                self.counters.inc("bus_query_errors", key_expr=key_expr)
                log.exception("query handler failed on %s", key)
                info = ErrorInfo(code=ErrorCode.INTERNAL, message=f"{type(exc).__name__}: {exc}")
                query.reply_err(info.model_dump_json().encode())
            else:
                query.reply(key, wire.encode(response))
        finally:
            query.drop()

    async def query(self, key: str, request: Message, response_model: type[R], timeout_s: float = 5.0) -> R:
        """Send `request` to the queryable on `key`; the first answer wins. Raises QueryTimeout
        when nobody answers in time, RemoteError when the peer answers with an error."""
        future: asyncio.Future = self.loop.create_future()

        def settle(result: tuple[str, bytes]) -> None:
            if not future.done():
                future.set_result(result)

        def on_reply(reply: zenoh.Reply) -> None:  # Zenoh thread
            if reply.ok is not None:
                result = ("ok", reply.ok.payload.to_bytes())
            else:
                result = ("err", reply.err.payload.to_bytes())
            self.loop.call_soon_threadsafe(settle, result)

        def on_done() -> None:  # Zenoh thread: the query finished
            self.loop.call_soon_threadsafe(settle, ("none", b""))

        self.session.get(
            key,
            zenoh.handlers.Callback(on_reply, on_done),
            payload=wire.encode(request),
            timeout=timeout_s,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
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
        for queryable in self._queryables:
            queryable.undeclare()
        for publisher in self._publishers.values():
            publisher.undeclare()
        self.session.close()

    async def __aenter__(self) -> Bus:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()
