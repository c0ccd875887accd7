"""The ranker's process wiring: the REST API (uvicorn inside `lgr_common.service.run`) and the
worker, each with its heartbeat (`ranker` and `ranker-worker`).

uvicorn's `Server.serve()` normally installs its own SIGINT/SIGTERM handlers, which would take
the signals away from `lgr_common.service.run` (whose stop event also closes the bus and
publishes the final "stopping" heartbeat). `_Server` leaves the signals to the service runtime;
on stop, the runtime's cleanup asks uvicorn to exit and waits for a graceful shutdown.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections.abc import Iterator

import uvicorn

from lgr_common.service import ServiceContext

from lgr_ranker.api import create_app
from lgr_ranker.core import Ranker
from lgr_ranker.settings import RankerSettings
from lgr_ranker.worker import Worker, open_queue

log = logging.getLogger(__name__)
STOP_TIMEOUT_S = 10.0


class _Server(uvicorn.Server):
    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


def bind(host: str, port: int) -> socket.socket:
    """The listening socket, bound before uvicorn starts so a taken port fails the service
    start with a clear error (uvicorn would `sys.exit` from inside the loop)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # IPPROTO_TCP explicitly: asyncio sets TCP_NODELAY on accepted connections only for sockets
    # whose proto says TCP; without it, Nagle and delayed ACKs add ~40 ms to keep-alive requests.
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(2048)
    sock.setblocking(False)
    return sock


async def api_main(ctx: ServiceContext[RankerSettings], host: str, port: int) -> None:
    settings = ctx.settings
    sock = bind(host, port)
    app = create_app(settings, counters=ctx.counters)
    config = uvicorn.Config(app, lifespan="on", log_config=None, access_log=False,
                            timeout_graceful_shutdown=5, server_header=False)
    server = _Server(config)
    serving = asyncio.create_task(server.serve(sockets=[sock]), name="uvicorn")

    async def stop() -> None:
        server.should_exit = True
        try:
            await asyncio.wait_for(asyncio.shield(serving), STOP_TIMEOUT_S)
        except asyncio.TimeoutError:
            server.force_exit = True
            serving.cancel()
        sock.close()

    ctx.on_stop(stop)
    while not server.started:
        if serving.done():
            serving.result()  # raises what stopped uvicorn
            raise RuntimeError("uvicorn stopped during startup")
        await asyncio.sleep(0.02)
    log.info("ranker API on http://%s:%d (%s)", host, port, "queue" if settings.redis_url else "inline")
    ctx.spawn(_report_ready(ctx, app), name="ready")


async def _report_ready(ctx: ServiceContext, app) -> None:  # type: ignore[no-untyped-def]
    await app.state.ranker_state.ready.wait()
    ctx.status = "ok"
    ctx.detail = f"{app.state.ranker_state.mode}, {app.state.ranker_state.ranker.backend.name}"


async def worker_main(ctx: ServiceContext[RankerSettings]) -> None:
    settings = ctx.settings
    if not settings.redis_url:
        raise RuntimeError("lgr ranker worker needs LGR_REDIS_URL (without Redis the API ranks inline)")
    ranker = Ranker.from_settings(settings, ctx.counters)
    queue = open_queue(settings.redis_url, settings.ranker_result_ttl_s, settings.ranker_visibility_timeout_s)
    worker = Worker(ranker, queue, ctx.counters, concurrency=settings.ranker_worker_concurrency)

    async def work() -> None:
        await ranker.warm_up()
        ctx.status, ctx.detail = "ok", f"consumer {worker.consumer}, {ranker.backend.name}"
        await worker.run(ctx.stop)

    running = asyncio.create_task(work(), name="worker")

    async def finish() -> None:
        # The stop event ends the worker's loop after its current job, which is then
        # acknowledged instead of waiting for another worker to claim it.
        try:
            await asyncio.wait_for(running, STOP_TIMEOUT_S)
        except asyncio.TimeoutError:
            log.warning("worker did not finish its job within %.0f s; another worker will claim it", STOP_TIMEOUT_S)
        except Exception:
            log.exception("worker failed")
        await ranker.close()
        await queue.close()

    ctx.on_stop(finish)
    # Shielded: the runtime cancels spawned tasks on stop, but a job in progress should finish.
    # A crash still reaches the runtime (logged, counted, status degraded).
    ctx.spawn(asyncio.shield(running))
