"""The ranker's process wiring: the REST API (uvicorn inside `lgr_common.service.run`, hosted by
`lgr_common.asgi`) and the worker, each with its heartbeat (`ranker` and `ranker-worker`).
"""

from __future__ import annotations

import asyncio
import logging

from lgr_common.asgi import serve_asgi
from lgr_common.service import ServiceContext

from lgr_ranker.api import create_app
from lgr_ranker.core import Ranker
from lgr_ranker.settings import RankerSettings
from lgr_ranker.worker import Worker, open_queue

log = logging.getLogger(__name__)
STOP_TIMEOUT_S = 10.0
"""How long a stopping worker waits for its current job."""


async def api_main(ctx: ServiceContext[RankerSettings], host: str, port: int) -> None:
    settings = ctx.settings
    app = create_app(settings, counters=ctx.counters)
    await serve_asgi(ctx, app, host, port, lifespan="on", name="uvicorn")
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
