"""The process runtime every service shares: logging, the bus, a heartbeat on
`lgr/{r}/health/{service}`, and a clean stop on SIGTERM or SIGINT.

    async def main(ctx: ServiceContext[PerceptionSettings]) -> None:   # subscriptions, tasks
        ctx.spawn(ctx.bus.subscribe(keys.views(), ViewsMessage).serve(on_views))
        ctx.status = "ok"

    def entry() -> None:
        serve("perception", PerceptionSettings(), main)

`main` may return after setting things up or run until cancelled; either way the service runs
until a stop signal. A spawned task that crashes is logged and counted (`task_crashes`) and
marks the service degraded; the service keeps running.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import socket
import sys
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from lgr_common import __version__, keys
from lgr_common.bus import Bus
from lgr_common.logs import setup_logging
from lgr_common.messages.health import Health, HealthStatus
from lgr_common.metrics import Counters
from lgr_common.settings import LgrSettings

log = logging.getLogger(__name__)
S = TypeVar("S", bound=LgrSettings)


@dataclass
class ServiceContext(Generic[S]):
    """What a service's `main` is given; `ServiceContext[MapperSettings]` types its settings."""

    name: str
    settings: S
    bus: Bus
    counters: Counters
    stop: asyncio.Event
    version: str = __version__
    status: HealthStatus = "starting"
    detail: str = ""
    started_at: float = field(default_factory=time.time)
    _tasks: set[asyncio.Task] = field(default_factory=set)
    _closers: list[Callable[[], Awaitable[None]]] = field(default_factory=list)

    def spawn(self, coroutine: Awaitable[object], name: str | None = None) -> asyncio.Task:
        """Run a background task for the life of the service."""
        task = asyncio.ensure_future(coroutine)
        if name:
            task.set_name(name)
        self._tasks.add(task)
        task.add_done_callback(self._task_done)
        return task

    def on_stop(self, closer: Callable[[], Awaitable[None]]) -> None:
        """Register an async cleanup, run (in reverse order) when the service stops."""
        self._closers.append(closer)

    def _task_done(self, task: asyncio.Task) -> None:
        self._tasks.discard(task)
        if task.cancelled() or self.stop.is_set():
            return
        exc = task.exception()
        if exc is not None:
            self.counters.inc("task_crashes")
            self.status, self.detail = "degraded", f"task {task.get_name()} crashed: {exc!r}"
            log.error("background task %s crashed", task.get_name(), exc_info=exc)

    def health(self) -> Health:
        return Health(
            service=self.name, robot_id=self.settings.robot_id, version=self.version, pid=os.getpid(),
            host=socket.gethostname(), status=self.status, detail=self.detail, started_at=self.started_at,
            time=time.time(), interval_s=self.settings.heartbeat_s, counters=self.counters.snapshot(),
        )

    def publish_health(self) -> None:
        self.bus.publish(keys.health(self.name, self.settings.robot_id), self.health())

    async def _close(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        for closer in reversed(self._closers):
            try:
                await closer()
            except Exception:
                log.exception("cleanup failed")


async def _heartbeat(ctx: ServiceContext) -> None:
    while True:
        try:
            ctx.publish_health()
        except Exception:
            log.exception("heartbeat failed")
        await asyncio.sleep(ctx.settings.heartbeat_s)


async def run(name: str, settings: LgrSettings, main: Callable[[ServiceContext], Awaitable[None]],
              version: str = __version__, zenoh_mode: str | None = None) -> int:
    """Run a service until SIGTERM/SIGINT; returns the process exit code."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    counters = Counters()
    bus = Bus.open(settings, service=name, counters=counters, mode=zenoh_mode)
    ctx = ServiceContext(name=name, settings=settings, bus=bus, counters=counters, stop=stop, version=version)
    heartbeat = asyncio.create_task(_heartbeat(ctx))
    main_task = asyncio.create_task(main(ctx))
    code = 0
    stop_wait = asyncio.create_task(stop.wait())
    done, _ = await asyncio.wait({main_task, stop_wait}, return_when=asyncio.FIRST_COMPLETED)
    if main_task in done and main_task.exception() is not None:
        log.error("%s failed to start", name, exc_info=main_task.exception())
        code = 1
    elif main_task in done:
        await stop_wait
    log.info("%s stopping", name)
    ctx.status = "stopping"
    with contextlib.suppress(Exception):
        ctx.publish_health()
    for task in (main_task, heartbeat, stop_wait):
        task.cancel()
    await asyncio.gather(main_task, heartbeat, stop_wait, return_exceptions=True)
    await ctx._close()
    bus.close()
    log.info("%s stopped", name)
    return code


def serve(name: str, settings: LgrSettings, main: Callable[[ServiceContext], Awaitable[None]],
          version: str = __version__, zenoh_mode: str | None = None) -> None:
    """Entry point helper: set up logging, run the service, exit with its code."""
    setup_logging(name, settings.log_level, settings.log_format)
    log.info("%s %s starting (robot %s)", name, version, settings.robot_id)
    sys.exit(asyncio.run(run(name, settings, main, version, zenoh_mode)))
