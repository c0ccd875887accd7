"""The REST API over real HTTP (inline mode): the contract's answers and errors, auth, size
limits, health, readiness and metrics; and a SIGTERM stops `lgr ranker api` cleanly."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

import httpx
import pytest
from pydantic import Field, model_validator

from lgr_common.messages import RankResponse
from lgr_common.metrics import Counters
from lgr_common.store import MemoryStore

from lgr_ranker import Ranker, RankerSettings
from lgr_ranker.api import create_app
from lgr_ranker.cache import RankCache

from tests.conftest import free_port
from tests.ranker.ranker_support import serving

BODY = {"target": "toilet", "candidates": [{"id": "v0", "objects": ["bed"]}, {"id": "v1", "objects": ["sink", "towel"]}]}


def app_for(backend, counters: Counters | None = None, **settings):
    counters = counters or Counters()
    ranker = Ranker(backend, RankCache(MemoryStore(), 60, counters), counters=counters)
    return create_app(RankerSettings(_env_file=None, **settings), counters=counters, ranker=ranker)


async def test_rank_answers_the_contract(embedding_backend) -> None:
    async with serving(app_for(embedding_backend)) as url, httpx.AsyncClient(base_url=url) as client:
        reply = await client.post("/v1/rank", json={**BODY, "request_id": "abc"})
        again = await client.post("/v1/rank", json={**BODY, "request_id": "abd"})
    assert reply.status_code == 200
    response = RankResponse.model_validate(reply.json())
    assert response.ranking == ["v1", "v0"] and response.request_id == "abc" and not response.cached
    assert response.rooms == {"v0": "bedroom", "v1": "bathroom"} and response.latency_ms > 0
    assert again.json()["cached"] is True and again.json()["request_id"] == "abd"


class V1Response(RankResponse):
    """A client of before `/v2/rank`: the response as it was, strict about unknown fields."""

    knowledge: None = Field(default=None, exclude=True)

    @model_validator(mode="before")
    @classmethod
    def _no_knowledge(cls, data: dict) -> dict:
        if "knowledge" in data:
            raise ValueError("unknown field 'knowledge'")
        return data


async def test_v2_adds_the_knowledge_v1_answers_as_before(embedding_backend) -> None:
    body = {**BODY, "candidates": [{"id": "v0", "objects": ["bed"], "frontier_cells": 200},
                                   {"id": "v1", "objects": ["sink", "towel"], "frontier_cells": 0},
                                   {"id": "v2", "objects": ["sink", "towel"], "frontier_cells": 200}]}
    async with serving(app_for(embedding_backend)) as url, httpx.AsyncClient(base_url=url) as client:
        v2 = await client.post("/v2/rank", json=body)
        v1 = await client.post("/v1/rank", json=body)
        cached = await client.post("/v2/rank", json=body)
    assert v2.status_code == v1.status_code == 200
    assert cached.json()["cached"] and cached.json()["knowledge"] == v2.json()["knowledge"]
    new = RankResponse.model_validate(v2.json())
    assert set(new.knowledge) == {"v0", "v1", "v2"} and sum(new.knowledge.values()) == pytest.approx(1.0, abs=1e-5)
    # Knowledge only: the same objects are the same belief, whatever the frontier beyond them;
    # the ranking still explores (v2 before v1).
    assert new.knowledge["v1"] == new.knowledge["v2"] > new.knowledge["v0"]
    assert new.ranking.index("v2") < new.ranking.index("v1")
    assert "knowledge" not in v1.json()
    old = V1Response.model_validate(v1.json())  # an old client still reads /v1
    assert old.ranking == new.ranking and old.scores == new.scores and old.cached  # the second ask: cached
    with pytest.raises(ValueError, match="knowledge"):
        V1Response.model_validate(v2.json())


@pytest.mark.parametrize(("body", "field"), [
    ({**BODY, "candidates": []}, ["body", "candidates"]),
    ({**BODY, "candidates": [{"id": "a"}, {"id": "a"}]}, ["body"]),
    ({**BODY, "candidates": [{"id": str(i)} for i in range(33)]}, ["body", "candidates"]),
    ({**BODY, "prompt_style": "poetic"}, ["body", "prompt_style"]),
    ({**BODY, "candidates": [{"id": ""}]}, ["body", "candidates", 0, "id"]),
    ({**BODY, "rrf_k": -1}, ["body", "rrf_k"]),
    ({**BODY, "target": ""}, ["body", "target"]),
    ({**BODY, "surprise": 1}, ["body", "surprise"]),
    ({"candidates": BODY["candidates"]}, ["body", "target"]),
])
async def test_invalid_requests_are_422_naming_the_field(embedding_backend, body: dict, field: list) -> None:
    counters = Counters()
    async with serving(app_for(embedding_backend, counters)) as url, httpx.AsyncClient(base_url=url) as client:
        reply = await client.post("/v1/rank", json=body)
    assert reply.status_code == 422
    assert any(error["loc"][:len(field)] == field for error in reply.json()["detail"]), reply.json()
    assert counters.get("invalid_requests") == 1


async def test_malformed_json_is_422(embedding_backend) -> None:
    async with serving(app_for(embedding_backend)) as url, httpx.AsyncClient(base_url=url) as client:
        reply = await client.post("/v1/rank", content=b'{"target": "toilet",', headers={"content-type": "application/json"})
    assert reply.status_code == 422


async def test_bearer_token(embedding_backend) -> None:
    counters = Counters()
    async with serving(app_for(embedding_backend, counters, ranker_auth_token="s3cret")) as url, \
            httpx.AsyncClient(base_url=url) as client:
        missing = await client.post("/v1/rank", json=BODY)
        wrong = await client.post("/v1/rank", json=BODY, headers={"Authorization": "Bearer nope"})
        right = await client.post("/v1/rank", json=BODY, headers={"Authorization": "Bearer s3cret"})
        health = await client.get("/healthz")
    assert missing.status_code == wrong.status_code == 401
    assert missing.headers["www-authenticate"] == "Bearer"
    assert right.status_code == 200 and health.status_code == 200
    assert counters.get("unauthorized_requests") == 2


async def test_oversized_bodies_are_413(embedding_backend) -> None:
    big = {**BODY, "candidates": [{"id": f"v{i}", "objects": ["x" * 60] * 100} for i in range(10)]}

    async def chunks():
        payload = httpx.Request("POST", "http://x", json=big).content
        for start in range(0, len(payload), 4096):
            yield payload[start:start + 4096]

    async with serving(app_for(embedding_backend, ranker_max_body_bytes=4096)) as url, \
            httpx.AsyncClient(base_url=url) as client:
        declared = await client.post("/v1/rank", json=big)
        streamed = await client.post("/v1/rank", content=chunks(), headers={"content-type": "application/json"})
        small = await client.post("/v1/rank", json=BODY)
    assert declared.status_code == 413 and streamed.status_code == 413
    assert small.status_code == 200


async def test_health_readiness_and_metrics(embedding_backend) -> None:
    async with serving(app_for(embedding_backend)) as url, httpx.AsyncClient(base_url=url) as client:
        for _ in range(50):
            if (await client.get("/readyz")).status_code == 200:
                break
            await asyncio.sleep(0.1)
        ready = await client.get("/readyz")
        await client.post("/v1/rank", json=BODY)
        await client.post("/v1/rank", json=BODY)
        metrics = (await client.get("/metrics")).text
        healthz = await client.get("/healthz")
    assert healthz.json() == {"status": "ok"}
    assert ready.json() == {"status": "ready", "mode": "inline", "backend": "embedding:all-MiniLM-L6-v2"}
    for line in ('lgr_http_requests_total{path="/v1/rank",status="200"} 2', "lgr_cache_hits_total 1",
                 'lgr_parse_status_total{status="ok"} 1', "# TYPE lgr_rank_latency_seconds histogram",
                 'lgr_rank_requests_total{backend="embedding:all-MiniLM-L6-v2",cached="true",style="paper"} 1'):
        assert line in metrics


async def test_backend_failure_is_503_with_retry_after() -> None:
    from tests.ranker.ranker_support import Script, chat_backend, fake_llm

    script = Script(steps=[500] * 50)
    async with serving(fake_llm("openai", script)) as llm:
        backend = chat_backend("openai", llm, retries=0)
        app = create_app(RankerSettings(_env_file=None), ranker=Ranker(backend))
        async with serving(app) as url, httpx.AsyncClient(base_url=url) as client:
            reply = await client.post("/v1/rank", json=BODY)
        await backend.close()
    assert reply.status_code == 503 and int(reply.headers["retry-after"]) >= 1
    assert reply.json()["error"]["code"] == "backend"


async def test_debug_returns_the_raw_model_text_of_each_step() -> None:
    """`debug: true`: each classification answer (by candidate) and the ranking answer, with the
    prompt style; computed afresh even when cached; without it, no `debug` key at all."""
    from tests.ranker.ranker_support import Script, chat_backend, fake_llm

    script = Script()
    async with serving(fake_llm("openai", script)) as llm:
        backend = chat_backend("openai", llm)
        async with serving(app_for(backend)) as url, httpx.AsyncClient(base_url=url) as client:
            plain = await client.post("/v1/rank", json=BODY)
            debug = await client.post("/v1/rank", json={**BODY, "debug": True})
            compact = await client.post("/v1/rank", json={**BODY, "debug": True, "prompt_style": "compact"})
            schema = (await client.get("/openapi.json")).json()
        await backend.close()
    assert plain.status_code == 200 and "debug" not in plain.json()
    RankResponse.model_validate(plain.json())  # the contract's shape, unchanged
    body = debug.json()
    assert body["cached"] is False and body["ranking"] == plain.json()["ranking"] and body["llm_calls"] == 3
    steps = body["debug"]["steps"]
    assert body["debug"]["prompt_style"] == "paper"
    assert [(s["step"], s["candidate"]) for s in steps] == [("classify", "v0"), ("classify", "v1"), ("rank", None)]
    assert "**bedroom**" in steps[0]["text"] and "**bathroom**" in steps[1]["text"]
    assert "1. bathroom from Step 2" in steps[2]["text"]
    assert len(script.requests) == 7  # 3 calls for the plain request, 3 again for the debug one, 1 compact
    assert compact.json()["debug"]["prompt_style"] == "compact"
    assert [s["step"] for s in compact.json()["debug"]["steps"]] == ["compact"]
    operation = schema["paths"]["/v1/rank"]["post"]
    assert operation["responses"]["200"]["content"]["application/json"]["example"]["debug"]["steps"]
    ref = operation["requestBody"]["content"]["application/json"]["schema"]["$ref"]
    request_schema = schema["components"]["schemas"][ref.rsplit("/", 1)[1]]
    assert request_schema["examples"][0]["debug"] is True and "debug" in request_schema["properties"]


async def test_debug_with_the_embedding_backend_has_no_model_text(embedding_backend) -> None:
    async with serving(app_for(embedding_backend)) as url, httpx.AsyncClient(base_url=url) as client:
        reply = await client.post("/v1/rank", json={**BODY, "debug": True})
    assert reply.json()["debug"] == {"prompt_style": "paper", "steps": []}


@pytest.mark.slow
async def test_sigterm_stops_the_api_cleanly(mesh) -> None:
    port = free_port()
    env = {**os.environ, **mesh.env("ranker"), "LGR_HEARTBEAT_S": "0.2"}
    env.pop("LGR_REDIS_URL", None)
    process = subprocess.Popen([sys.executable, "-m", "lgr_cli", "ranker", "api", "--host", "127.0.0.1",
                                "--port", str(port)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
    try:
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{port}") as client:
            for _ in range(600):
                try:
                    if (await client.get("/readyz")).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                await asyncio.sleep(0.1)
            assert (await client.post("/v1/rank", json=BODY)).status_code == 200
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, output
    assert "ranker stopping" in output and "ranker stopped" in output
    assert "Finished server process" in output  # uvicorn shut down gracefully, not cancelled
    with __import__("socket").socket() as probe:  # the port is free again
        probe.bind(("127.0.0.1", port))
