"""The ranker's core: a RankRequest in, a RankResponse out.

    ranker = Ranker.from_settings(RankerSettings())     # embedding backend by default
    response = await ranker.rank(request)                # deterministic: same request, same answer
    await ranker.close()

Used inline by the REST API (which `lgr eval --mode inprocess` serves in its own process, over
an ASGI transport), and by every worker. It normalises the request (`lgr_ranker.query`), answers from the cache when it can,
else asks the backend (which follows the paper's two steps and always returns a permutation),
turns the ranking into reciprocal-rank scores 1/(k + r) and passes on the backend's knowledge,
P(target | candidate) (its ranking's normalised reciprocal ranks when it has none), caches and
counts. A backend that
fails raises `BackendError`; nothing is cached then.
"""

from __future__ import annotations

import logging
import time

from lgr_common.errors import BackendError
from lgr_common.logs import log_context
from lgr_common.messages.ranking import (ParseInfo, PromptStyle, RankRequest, RankResponse, rank_distribution,
                                         reciprocal_rank)
from lgr_common.metrics import Counters
from lgr_common.store import open_store

from lgr_ranker.backends import RankerBackend, build_backend
from lgr_ranker.cache import RankCache, cache_key
from lgr_ranker.messages import DebugInfo, RankerResponse, StepAnswer
from lgr_ranker.query import Query, RankOutcome, normalise
from lgr_ranker.settings import RankerConfig, RankerSettings

log = logging.getLogger(__name__)


def describe_metrics(counters: Counters) -> None:
    for name, text in {
        "rank_requests": "Rankings answered, by backend, prompt style and whether cached",
        "rank_latency_seconds": "Time to answer one ranking",
        "parse_status": "Rankings by parse status (ok, repaired, fallback)",
        "cache_hits": "Rankings answered from the cache",
        "cache_misses": "Rankings the backend had to compute",
        "cache_errors": "Cache operations that failed (served without cache)",
        "backend_errors": "Failed calls to a language-model backend, by reason",
        "backend_retries": "Retried calls to a language-model backend",
        "rank_failures": "Rankings that failed because the backend failed",
        "room_parse_failures": "Classification answers that named no room category",
        "llm_calls": "Model calls made by the backend (paper style: one per view plus the ranking)",
    }.items():
        counters.describe(name, text)


class Ranker:
    def __init__(self, backend: RankerBackend, cache: RankCache | None = None, *,
                 prompt_style: PromptStyle = "paper", counters: Counters | None = None) -> None:
        self.backend = backend
        self.cache = cache
        self.prompt_style: PromptStyle = prompt_style
        self.counters = counters or Counters()
        describe_metrics(self.counters)

    @classmethod
    def from_settings(cls, settings: RankerSettings, counters: Counters | None = None) -> Ranker:
        return cls.from_config(RankerConfig.from_settings(settings), counters)

    @classmethod
    def from_config(cls, config: RankerConfig, counters: Counters | None = None) -> Ranker:
        """The backend is built, not loaded: `warm_up()` (or the first `rank`) loads it."""
        counters = counters or Counters()
        store = open_store(config.redis_url, namespace="lgr:ranker", max_items=config.cache_items)
        return cls(build_backend(config, counters), RankCache(store, config.cache_ttl_s, counters),
                   prompt_style=config.prompt_style, counters=counters)

    @property
    def ready(self) -> bool:
        return self.backend.ready

    async def warm_up(self) -> None:
        await self.backend.warm_up()

    async def close(self) -> None:
        await self.backend.close()
        if self.cache is not None:
            await self.cache.close()

    def query(self, request: RankRequest) -> Query:
        query = normalise(request, self.prompt_style)
        if getattr(request, "debug", False):
            query = Query(query.target, query.candidates, query.room_categories, query.style, debug=True)
        return query

    def key(self, query: Query) -> str:
        return cache_key(self.backend.name, self.backend.fingerprint, query)

    async def cached(self, request: RankRequest) -> RankResponse | None:
        """The cached answer for a request, or None (used by the API before queueing a job)."""
        started = time.perf_counter()
        query = self.query(request)
        if self.cache is None or query.debug:  # a debug request wants this call's model text
            return None
        hit = await self.cache.get(self.key(query))
        if hit is None:
            return None
        try:
            knowledge = hit.get("knowledge")
            outcome = RankOutcome(order=tuple(hit["order"]), rooms=tuple(hit["rooms"]),
                                  parse=ParseInfo.model_validate(hit["parse"]), llm_calls=int(hit["llm_calls"]),
                                  knowledge=None if knowledge is None else tuple(float(v) for v in knowledge))
        except (KeyError, TypeError, ValueError):
            self.counters.inc("cache_errors", op="decode")
            return None
        if len(outcome.rooms) != len(query.candidates):
            return None
        self.counters.inc("cache_hits")
        # No model was asked this time: a cached answer reports zero calls.
        outcome = RankOutcome(order=outcome.order, rooms=outcome.rooms, parse=outcome.parse, llm_calls=0,
                              knowledge=outcome.knowledge)
        return self._respond(request, query, outcome, cached=True, started=started)

    async def rank(self, request: RankRequest) -> RankResponse:
        """The answer; a `RankerResponse` carrying `debug` when the request asked for it."""
        started = time.perf_counter()
        with log_context(request=request.request_id):
            hit = await self.cached(request)
            if hit is not None:
                return hit
            query = self.query(request)
            self.counters.inc("cache_misses")
            try:
                outcome = await self.backend.rank(query)
            except BackendError:
                self.counters.inc("rank_failures", backend=self.backend.name)
                raise
            self.counters.inc("llm_calls", outcome.llm_calls, backend=self.backend.name)
            self.counters.inc("parse_status", status=outcome.parse.status)
            if outcome.parse.status != "ok":
                log.info("ranking %s: %s", outcome.parse.status, outcome.parse.detail)
            if self.cache is not None:
                await self.cache.put(self.key(query), {
                    "order": list(outcome.order), "rooms": list(outcome.rooms),
                    "parse": outcome.parse.model_dump(), "llm_calls": outcome.llm_calls,
                    "knowledge": None if outcome.knowledge is None else list(outcome.knowledge)})
            return self._respond(request, query, outcome, cached=False, started=started)

    def _respond(self, request: RankRequest, query: Query, outcome: RankOutcome, *, cached: bool,
                 started: float) -> RankResponse:
        response = self._response(request, query, outcome, cached=cached, started=started)
        if not query.debug:
            return response
        steps = [StepAnswer(step=t.step, candidate=t.candidate, text=t.text) for t in outcome.raw]
        return RankerResponse(**dict(response), debug=DebugInfo(prompt_style=query.style, steps=steps))

    def _response(self, request: RankRequest, query: Query, outcome: RankOutcome, *, cached: bool,
                  started: float) -> RankResponse:
        ids = [c.id for c in query.candidates]
        ranking = [ids[i] for i in outcome.order]
        latency_s = time.perf_counter() - started
        knowledge = outcome.knowledge or rank_distribution(len(ids), outcome.order, request.rrf_k)
        self.counters.inc("rank_requests", backend=self.backend.name, style=query.style, cached=str(cached).lower())
        self.counters.observe("rank_latency_seconds", latency_s, cached=str(cached).lower())
        return RankResponse(
            ranking=ranking,
            scores={cid: reciprocal_rank(r, request.rrf_k) for r, cid in enumerate(ranking, start=1)},
            rooms=dict(zip(ids, outcome.rooms)),
            knowledge={cid: round(p, 6) for cid, p in zip(ids, knowledge)},
            backend=self.backend.name,
            parse=outcome.parse,
            cached=cached,
            llm_calls=outcome.llm_calls,
            latency_ms=round(latency_s * 1000.0, 3),
            request_id=request.request_id,
        )
