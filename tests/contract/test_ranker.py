"""The ranker's REST contract (DESIGN §5): the OpenAPI document describes /v1/rank and /v2/rank with the
shared lgr_common models and limits, and a schemathesis run against it, on a real HTTP server
with the real embedding backend, never gets a 5xx or an answer that breaks the schema."""

from __future__ import annotations

import asyncio
import math
import zlib

import httpx
import hypothesis
import pytest
import schemathesis
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import response_schema_conformance

from lgr_common.messages import MAX_CANDIDATES, RankResponse, knowledge_distribution, rank_distribution
from lgr_common.metrics import Counters
from lgr_common.store import MemoryStore

from lgr_ranker import Ranker, RankerConfig, RankerSettings
from lgr_ranker.api import create_app
from lgr_ranker.backends.embedding import EmbeddingBackend
from lgr_ranker.cache import RankCache

from tests.ranker.ranker_support import serving


@pytest.fixture(scope="module")
def backend() -> EmbeddingBackend:
    loaded = EmbeddingBackend.from_config(RankerConfig())
    loaded._ensure_loaded()
    return loaded


def app(backend: EmbeddingBackend, **settings):
    counters = Counters()
    ranker = Ranker(backend, RankCache(MemoryStore(), 60, counters), counters=counters)
    return create_app(RankerSettings(_env_file=None, **settings), counters=counters, ranker=ranker)


async def test_openapi_document(backend) -> None:
    async with serving(app(backend)) as url, httpx.AsyncClient(base_url=url) as client:
        document = (await client.get("/openapi.json")).json()
    for path in ("/v1/rank", "/v2/rank"):
        assert {"200", "401", "413", "422", "503"} <= set(document["paths"][path]["post"]["responses"])
    schemas = document["components"]["schemas"]
    request = schemas["RankRequest"]
    assert request["required"] == ["target", "candidates"]
    assert request["properties"]["candidates"]["maxItems"] == MAX_CANDIDATES
    assert set(request["properties"]) == {"target", "candidates", "room_categories", "rrf_k", "prompt_style",
                                          "request_id", "debug"}
    assert set(RankResponse.model_fields) <= set(schemas["RankResponse"]["properties"])
    assert {"/healthz", "/readyz", "/metrics"} <= set(document["paths"])


@pytest.mark.slow
async def test_schemathesis_finds_no_server_error(backend) -> None:
    async with serving(app(backend, ranker_auth_token="t0ken")) as url:
        statuses = await asyncio.to_thread(fuzz, url)
    # The run reached ranking itself, not only the validation and auth in front of it.
    assert statuses.get(200, 0) >= 10 and statuses.get(422, 0) >= 1 and statuses.get(401, 0) >= 1
    assert not [s for s in statuses if s >= 500]


def fuzz(url: str) -> dict[int, int]:
    statuses: dict[int, int] = {}
    schema = schemathesis.openapi.from_url(f"{url}/openapi.json")
    for result in schema.get_all_operations():
        operation = result.ok()

        @hypothesis.settings(max_examples=40, deadline=None, derandomize=True, database=None,
                             suppress_health_check=list(hypothesis.HealthCheck))
        @hypothesis.given(case=operation.as_strategy())
        def check(case) -> None:
            # Half the cases carry the right token, so the body validation behind auth is reached too.
            token = "t0ken" if zlib.crc32(repr(case.body).encode()) % 4 else "wrong"
            response = case.call(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=30)
            statuses[response.status_code] = statuses.get(response.status_code, 0) + 1
            case.validate_response(response, checks=[not_a_server_error, response_schema_conformance])

        check()
    return statuses


def test_rank_and_knowledge_distributions() -> None:
    # Best first 2, 0, 1: reciprocal ranks 1/2, 1/3, 1 over their sum 11/6.
    assert rank_distribution(3, [2, 0, 1]) == pytest.approx([3 / 11, 2 / 11, 6 / 11])
    assert sum(rank_distribution(5, [4, 3, 2, 1, 0], k=60.0)) == pytest.approx(1.0)
    p = knowledge_distribution([0.3, 0.2, 0.2], 0.1)
    assert p == pytest.approx([math.e / (math.e + 2), 1 / (math.e + 2), 1 / (math.e + 2)])
    assert knowledge_distribution([1000.0, 0.0], 0.01) == pytest.approx([1.0, 0.0])  # no overflow
    with pytest.raises(ValueError, match="temperature"):
        knowledge_distribution([0.1], 0.0)
