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

A package, one module per concern: `config` (the Zenoh session from settings), `transports`
(Zenoh and loopback), `subscription` (`Received`, `Subscription`), `bus` (`Bus`, `LoopbackBus`).
Import from the package: `from lgr_common.bus import Bus, Loopback, LoopbackBus, Received`.
"""

from lgr_common.bus.bus import Bus, LoopbackBus
from lgr_common.bus.config import open_session, zenoh_config
from lgr_common.bus.subscription import BusClosed, Received, Subscription
from lgr_common.bus.transports import Deliver, Loopback, LoopbackTransport, Request, Transport, ZenohTransport

__all__ = ["Bus", "BusClosed", "Deliver", "Loopback", "LoopbackBus", "LoopbackTransport", "Received", "Request",
           "Subscription", "Transport", "ZenohTransport", "open_session", "zenoh_config"]
