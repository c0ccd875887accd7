"""Everything on the bus as contract messages, for tools that watch rather than take part
(`lgr record`, `lgr rerun`, `lgr eval --rerun` in services mode).

    tap = BusTap(bus.session, "lgr/**", handler)   # handler(Tapped) runs on the tap's own thread
    ...
    tap.close()                                      # drains what is queued, then stops

A tap is a plain Zenoh subscriber whose callback only copies the payload into a bounded queue;
decoding (by the model name the frame announces, see `lgr_common.wire.type_name`) and the
handler run on one worker thread. So a slow handler (a Rerun viewer that is not there, a slow
disk) never blocks Zenoh nor the publishers: when the queue is full the newest frame is dropped
and counted (`tap_dropped`). Frames that are not valid LGR messages are counted (`tap_invalid`)
and logged, never fatal.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from lgr_common import messages, wire
from lgr_common.errors import ContractError
from lgr_common.messages.base import Message
from lgr_common.metrics import Counters

log = logging.getLogger(__name__)

MESSAGE_TYPES: dict[str, type[Message]] = {
    name: model for name in messages.__all__
    if isinstance(model := getattr(messages, name), type) and issubclass(model, Message) and model is not Message
}
"""Every wire message of `lgr_common.messages` by its class name (the name a frame carries)."""


@dataclass(frozen=True)
class Tapped:
    key: str
    message: Message
    time_ns: int
    """When the tap received it (wall clock, ns since the epoch)."""
    size: int
    """Bytes of the frame on the wire."""


def decode_any(payload: bytes) -> Message:
    """Decode a frame of any known message type; ContractError when it is none."""
    name = wire.type_name(payload)
    model = MESSAGE_TYPES.get(name)
    if model is None:
        raise ContractError(f"unknown message type {name!r}")
    return wire.decode(model, payload)


_STOP = object()


class BusTap:
    def __init__(self, session: zenoh.Session, key_expr: str, handler: Callable[[Tapped], None], *,
                 capacity: int = 512, counters: Counters | None = None) -> None:
        self.key_expr, self.handler = key_expr, handler
        self.counters = counters or Counters()
        self._queue: queue.Queue = queue.Queue(maxsize=capacity)
        self._thread = threading.Thread(target=self._work, name=f"tap {key_expr}", daemon=True)
        self._thread.start()
        self._subscriber = session.declare_subscriber(key_expr, self._on_sample)
        self._closed = False

    def _on_sample(self, sample: zenoh.Sample) -> None:  # Zenoh thread: copy and go
        try:
            self._queue.put_nowait((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))
        except queue.Full:
            self.counters.inc("tap_dropped")

    def _work(self) -> None:
        while (item := self._queue.get()) is not _STOP:
            key, payload, time_ns = item
            try:
                message = decode_any(payload)
            except ContractError as exc:
                self.counters.inc("tap_invalid")
                log.warning("tap: skipped an invalid frame on %s: %s", key, exc)
                continue
            self.counters.inc("tap_received")
            try:
                self.handler(Tapped(key, message, time_ns, len(payload)))
            except Exception:
                self.counters.inc("tap_handler_errors")
                log.exception("tap: handler failed on %s", key)

    def close(self, timeout_s: float = 30.0) -> None:
        """Stop listening, handle what is already queued, stop the thread."""
        if self._closed:
            return
        self._closed = True
        try:
            self._subscriber.undeclare()
        except Exception:  # the session may already be closed
            pass
        self._queue.put(_STOP)
        self._thread.join(timeout_s)
