"""The ranker's REST contract (DESIGN §5): the OpenAPI document describes /v1/rank with the
shared lgr_common models and limits, and a schemathesis run against it, on a real HTTP server
with the real embedding backend, never gets a 5xx or an answer that breaks the schema."""

from __future__ import annotations

import asyncio
import zlib

import httpx
import hypothesis
import pytest
import schemathesis
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import response_schema_conformance

from lgr_common.messages import MAX_CANDIDATES, RankResponse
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
    operation = document["paths"]["/v1/rank"]["post"]
    assert {"200", "401", "413", "422", "503"} <= set(operation["responses"])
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
