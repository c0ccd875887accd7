"""The ranker's REST API (DESIGN §5): `POST /v2/rank`, `POST /v1/rank` (the same without the
response's `knowledge`), `/healthz`, `/readyz`, `/metrics`.

    app = create_app(RankerSettings(), counters=Counters())     # resources open in lifespan

Without `LGR_REDIS_URL` the API ranks inline. With it, a cached answer is served at once, a
repeated `request_id` gets its first answer, and anything else becomes a job for the workers
(`lgr_ranker.queue`); no answer within `LGR_RANKER_JOB_TIMEOUT_S` is a 503 with Retry-After.
If Redis itself is unreachable the API ranks inline, without cache (`LGR_RANKER_INLINE_FALLBACK`).

Errors: 422 names the offending field; 401 when `LGR_RANKER_AUTH_TOKEN` is set and the bearer
token is missing or wrong; 413 for a body over `LGR_RANKER_MAX_BODY_BYTES`; 503 with
Retry-After when no worker answers in time or the language model is unavailable. Nothing a
client sends can cause a 500.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Annotated

from fastapi import Depends, FastAPI, Request
from fastapi.exception_handlers import request_validation_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse, Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from lgr_common.errors import BackendError, ErrorCode, ErrorInfo
from lgr_common.messages.ranking import RankRequest, RankResponse
from lgr_common.metrics import Counters
from lgr_common.rest import BearerToken, add_healthz

from lgr_ranker import __version__
from lgr_ranker.core import Ranker
from lgr_ranker.messages import EXAMPLE_RESPONSE, RankerRequest, RankerResponse, wire_json
from lgr_ranker.queue import JobFailed, JobQueue, QueueUnavailable, new_job_id
from lgr_ranker.settings import RankerSettings
from lgr_ranker.worker import open_queue

log = logging.getLogger(__name__)


class Unavailable(Exception):
    """Answered as 503 with Retry-After."""

    def __init__(self, message: str, retry_after_s: float, code: ErrorCode = ErrorCode.TIMEOUT) -> None:
        super().__init__(message)
        self.message, self.retry_after_s, self.code = message, retry_after_s, code


@dataclass
class RankerState:
    """What the app holds for its lifetime (created in `lifespan`)."""

    settings: RankerSettings
    counters: Counters
    ranker: Ranker
    queue: JobQueue | None
    token: str | None = None
    """The bearer token POST /v1/rank requires (None: no auth)."""
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    tasks: list[asyncio.Task] = field(default_factory=list)

    @property
    def mode(self) -> str:
        return "queue" if self.queue is not None else "inline"


class BodyLimit:
    """413 for a body over `max_bytes` (by Content-Length, or counted while streaming), and
    request counts and latency per route for /metrics. Pure ASGI: no per-request task."""

    def __init__(self, app: ASGIApp, max_bytes: int, counters: Counters) -> None:
        self.app, self.max_bytes, self.counters = app, max_bytes, counters

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        path = scope["path"] if scope["path"] in ("/v1/rank", "/v2/rank", "/healthz", "/readyz", "/metrics") else "other"
        status = {"code": 500}

        async def counted_send(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            declared = dict(scope.get("headers") or []).get(b"content-length")
            if declared is not None and declared.isdigit():
                # The HTTP parser holds a body to its declared length, so checking that is enough.
                if int(declared) > self.max_bytes:
                    await self._too_large(counted_send)
                    return
                await self.app(scope, receive, counted_send)
                return
            if scope["method"] not in ("POST", "PUT", "PATCH"):
                await self.app(scope, receive, counted_send)
                return
            # A chunked body: read it up to the limit, then hand it on.
            body, more = bytearray(), True
            while more:
                message = await receive()
                if message["type"] == "http.disconnect":
                    return
                body += message.get("body", b"")
                more = message.get("more_body", False)
                if len(body) > self.max_bytes:
                    await self._too_large(counted_send)
                    return
            replayed = False

            async def replay() -> Message:
                nonlocal replayed
                if replayed:
                    return await receive()
                replayed = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}

            await self.app(scope, replay, counted_send)
        finally:
            self.counters.inc("http_requests", path=path, status=status["code"])
            self.counters.observe("http_latency_seconds", time.perf_counter() - started, path=path)

    async def _too_large(self, send: Send) -> None:
        response = JSONResponse({"detail": f"request body exceeds {self.max_bytes} bytes"}, status_code=413)
        await response({"type": "http"}, _no_body, send)


async def _no_body() -> Message:
    return {"type": "http.request", "body": b"", "more_body": False}


def create_app(settings: RankerSettings | None = None, *, counters: Counters | None = None,
               ranker: Ranker | None = None) -> FastAPI:
    """The ASGI app. `ranker` replaces the one built from settings (tests, embedding)."""
    settings = settings or RankerSettings()
    counters = counters or Counters()
    for name, text in {"http_requests": "HTTP requests by path and status",
                       "http_latency_seconds": "HTTP request latency by path",
                       "invalid_requests": "Requests rejected with 422",
                       "unauthorized_requests": "Requests rejected with 401",
                       "queue_depth": "Ranking jobs waiting or running on workers",
                       "queue_timeouts": "Jobs no worker answered in time (503)",
                       "queue_errors": "Failed calls to the Redis queue",
                       "inline_fallbacks": "Rankings done inline because Redis was unreachable"}.items():
        counters.describe(name, text)
    token = settings.ranker_auth_token.get_secret_value() if settings.ranker_auth_token else None
    bearer = BearerToken(token, on_refused=lambda: counters.inc("unauthorized_requests"))

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        queue = (open_queue(settings.redis_url, settings.ranker_result_ttl_s, settings.ranker_visibility_timeout_s)
                 if settings.redis_url else None)
        state = RankerState(settings, counters, ranker or Ranker.from_settings(settings, counters), queue, token)
        app.state.ranker_state = state
        state.tasks.append(asyncio.create_task(_become_ready(state)))
        try:
            yield
        finally:
            for task in state.tasks:
                task.cancel()
            await asyncio.gather(*state.tasks, return_exceptions=True)
            if ranker is None:  # close only what this app created; a given ranker is its owner's
                await state.ranker.close()
            if queue is not None:
                await queue.close()

    app = FastAPI(title="LGR ranker", version=__version__, lifespan=lifespan,
                  description="Ranks candidate views (or frontiers) by how likely each leads to the target, "
                              "with the two prompts of LGR: LLM-Guided Ranking of Frontiers for Object Goal "
                              "Navigation.")
    app.add_middleware(BodyLimit, max_bytes=settings.ranker_max_body_bytes, counters=counters)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        counters.inc("invalid_requests")
        return await request_validation_exception_handler(request, exc)

    @app.exception_handler(Unavailable)
    async def unavailable(request: Request, exc: Unavailable) -> JSONResponse:
        retry = max(1, round(exc.retry_after_s))
        body = {"detail": exc.message, "error": ErrorInfo(code=exc.code, message=exc.message).model_dump(mode="json")}
        return JSONResponse(body, status_code=503, headers={"Retry-After": str(retry)})

    responses = {200: {"content": {"application/json": {"example": EXAMPLE_RESPONSE}}},
                 401: {"description": "Missing or wrong bearer token"},
                 413: {"description": "Request body too large"},
                 503: {"description": "No worker answered in time, or the language model is unavailable; "
                                      "see Retry-After"}}
    debug_note = ("`debug: true` adds the raw model text of each step (chat backends) and the prompt "
                  "style; such a request is computed afresh, never answered from the cache.")

    async def answer(body: RankerRequest, request: Request, version: int) -> Response:
        # The state and the token check are read here rather than through dependencies: a cache
        # hit is a fraction of a millisecond, and each dependency costs about as much again.
        started = time.perf_counter()
        state: RankerState = request.app.state.ranker_state
        if state.token is not None:
            bearer.check(request.headers.get("authorization"))
        response = await _rank(state, body)
        response.latency_ms = round((time.perf_counter() - started) * 1000.0, 3)
        # Serialised here, once: the model is already valid, so FastAPI's response_model pass
        # (validate again, then encode) would only add latency to every cache hit.
        return Response(wire_json(response, version), media_type="application/json")

    @app.post("/v2/rank", response_model=RankerResponse, responses=responses,
              summary="Rank candidates for a target, with the backend's P(target | candidate) (`knowledge`)",
              description=debug_note)
    async def rank_v2(body: RankerRequest, request: Request) -> Response:
        return await answer(body, request, 2)

    @app.post("/v1/rank", response_model=RankerResponse, responses=responses,
              summary="Rank candidates for a target (a permutation of the candidate ids, best first); "
                      "the response of before `/v2/rank` (no `knowledge`)",
              description=debug_note)
    async def rank(body: RankerRequest, request: Request) -> Response:
        return await answer(body, request, 1)

    add_healthz(app)

    @app.get("/readyz", summary="Readiness: the backend is loaded (inline) or the queue is reachable",
             responses={503: {"description": "Not ready yet"}})
    async def readyz(state: State) -> JSONResponse:
        ready = state.ready.is_set()
        body = {"status": "ready" if ready else "starting", "mode": state.mode, "backend": state.ranker.backend.name}
        return JSONResponse(body, status_code=200 if ready else 503)

    @app.get("/metrics", response_class=PlainTextResponse, summary="Prometheus metrics")
    async def metrics(state: State) -> PlainTextResponse:
        if state.queue is not None:
            with contextlib.suppress(QueueUnavailable):
                counters.set("queue_depth", await state.queue.depth())
        return PlainTextResponse(counters.prometheus(), media_type="text/plain; version=0.0.4")

    return app


def state_of(request: Request) -> RankerState:
    return request.app.state.ranker_state


State = Annotated[RankerState, Depends(state_of)]


async def _become_ready(state: RankerState) -> None:
    """Inline: load the backend. Queue: wait until Redis answers and the group exists."""
    if state.queue is None:
        await state.ranker.warm_up()
    else:
        while True:
            try:
                await state.queue.ensure_group()
                break
            except QueueUnavailable as exc:
                state.counters.inc("queue_errors")
                log.warning("queue unavailable, retrying: %s", exc)
                await asyncio.sleep(1.0)
    state.ready.set()
    log.info("ranker ready (%s, %s)", state.mode, state.ranker.backend.name)


async def _inline(state: RankerState, body: RankRequest) -> RankResponse:
    try:
        return await state.ranker.rank(body)
    except BackendError as exc:
        retry = exc.detail.get("retry_after_s") or state.settings.ranker_retry_after_s
        raise Unavailable(f"language model unavailable: {exc.message}", retry, ErrorCode.BACKEND) from None


async def _rank(state: RankerState, body: RankRequest) -> RankResponse:
    if state.queue is None:
        return await _inline(state, body)
    hit = await state.ranker.cached(body)
    if hit is not None:
        return hit
    job_id = new_job_id(body)
    try:
        if body.request_id and not getattr(body, "debug", False):
            earlier = await state.queue.result(job_id)
            if isinstance(earlier, RankResponse):
                return earlier
        await state.queue.submit(job_id, body)
        outcome = await state.queue.wait(job_id, state.settings.ranker_job_timeout_s)
    except QueueUnavailable as exc:
        state.counters.inc("queue_errors")
        if not state.settings.ranker_inline_fallback:
            raise Unavailable(f"job queue unavailable: {exc.message}", state.settings.ranker_retry_after_s,
                              ErrorCode.TRANSPORT) from None
        state.counters.inc("inline_fallbacks")
        log.warning("job queue unavailable, ranking inline: %s", exc)
        return await _inline(state, body)
    if outcome is None:
        state.counters.inc("queue_timeouts")
        raise Unavailable(f"no ranker worker answered within {state.settings.ranker_job_timeout_s:g} s",
                          state.settings.ranker_retry_after_s)
    if isinstance(outcome, JobFailed):
        retry = outcome.retry_after_s or state.settings.ranker_retry_after_s
        raise Unavailable(f"ranking failed: {outcome.error.message}", retry, outcome.error.code)
    return outcome
