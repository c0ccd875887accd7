"""The `llm` backend with the real Gemma 3 270M model on torch (the `[llm]` extra, installed by
`make venv`), and the `openai` backend's paper-style requests sent to llama.cpp's own
OpenAI-compatible server (`llama-server`, prebuilt in the `xllamacpp` wheel of
requirements-dev.txt) running the same GGUF file: the end-to-end check of that backend against a
real model and a real server."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest

pytest.importorskip("gguf", reason='the `llm` extra is not installed: pip install -e "services/ranker[llm]" (make venv does)')

from lgr_common.messages import RankRequest  # noqa: E402
from lgr_common.metrics import Counters  # noqa: E402

from lgr_ranker import Ranker  # noqa: E402
from lgr_ranker.backends.chat import ChatBackend  # noqa: E402
from lgr_ranker.backends.http import CircuitBreaker, ResilientPost, http_client  # noqa: E402
from lgr_ranker.backends.llm import LlmBackend, model_path  # noqa: E402
from lgr_ranker.backends.openai import OpenAIChat  # noqa: E402
from lgr_ranker.prompts import load_prompts  # noqa: E402
from lgr_ranker.settings import RankerConfig  # noqa: E402


VIEWS = [{"id": "north", "objects": ["bed", "pillow"]}, {"id": "east", "objects": ["refrigerator", "stove"]},
         {"id": "south", "objects": ["toilet", "sink"]}, {"id": "west", "objects": []}]


@pytest.fixture(scope="module")
def llm() -> LlmBackend:
    backend = LlmBackend.from_config(RankerConfig(backend="llm", model="gemma-3-270m-q4_k_m"))
    backend._ensure_loaded()
    return backend


def request(target: str = "toilet", **fields) -> RankRequest:
    return RankRequest.model_validate({"target": target, "candidates": VIEWS, **fields})


async def test_the_papers_steps_with_a_real_model(llm: LlmBackend) -> None:
    ranker = Ranker(llm)
    response = await ranker.rank(request())
    assert sorted(response.ranking) == sorted(v["id"] for v in VIEWS)
    assert set(response.rooms.values()) <= set(request().room_categories)
    assert response.backend == "llm:gemma-3-270m-q4_k_m" and response.parse.status == "ok"
    assert response.ranking[0] == "south"  # the view that shows the target
    # Its knowledge: a distribution, most of it on the view that shows the target (log 1 = 0).
    assert sum(response.knowledge.values()) == pytest.approx(1.0, abs=1e-5)
    assert max(response.knowledge, key=response.knowledge.get) == "south"
    # 4 distinct views + the target's room, each one pass at least (more where names share a token)
    assert response.llm_calls >= 5
    again = await Ranker(llm).rank(request())
    assert again.ranking == response.ranking and again.rooms == response.rooms  # deterministic
    assert again.llm_calls == 0  # every question was asked before (cached per text)


def test_room_names_are_scored_from_one_pass_and_shared_tokens_walked(llm: LlmBackend) -> None:
    scorer = llm._ensure_loaded()
    rooms = ("bathroom", "bedroom", "living room", "living area")
    before = scorer.passes
    scores = scorer.room_logprobs("In a house, a toilet is usually found in the", rooms)
    assert np.exp(scores).sum() == pytest.approx(1.0)
    assert scores[2] != scores[3]  # "living" is shared: a second pass tells them apart
    assert scorer.passes - before == 2
    first = scorer.room_logprobs("In a house, a toilet is usually found in the", ("bathroom", "bedroom", "kitchen"))
    assert ("bathroom", "bedroom", "kitchen")[int(np.argmax(first))] == "bathroom"


async def test_debug_shows_each_step(llm: LlmBackend) -> None:
    from lgr_ranker.messages import RankerRequest

    response = await Ranker(llm).rank(RankerRequest.model_validate({"target": "bed", "candidates": VIEWS,
                                                                    "debug": True}))
    steps = response.debug.steps
    assert [s.step for s in steps] == ["classify"] * 4 + ["most_likely_room", "rank"]
    assert steps[4].text in request().room_categories


SERVER = """
import sys, xllamacpp
params = xllamacpp.CommonParams()
params.model.path = sys.argv[1]
params.n_ctx = 2048
params.cpuparams.n_threads = 1
params.cpuparams_batch.n_threads = 1
params.sampling.seed = 0
server = xllamacpp.Server(params)
print(server.listening_address, flush=True)
sys.stdin.read()  # serves until the test closes our stdin
"""


async def test_openai_backend_against_llama_server_with_the_same_model(tmp_path) -> None:
    pytest.importorskip("xllamacpp", reason="xllamacpp (llama.cpp's server, prebuilt) is not installed: "
                                            "pip install -r requirements-dev.txt (make venv does)")
    log = (tmp_path / "server.log").open("wb")
    # Its log goes to a file: a pipe nobody reads would fill and stall the server.
    server = subprocess.Popen([sys.executable, "-c", SERVER, str(model_path())], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=log, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    try:
        address = server.stdout.readline().decode().strip()
        assert address.startswith("http://127.0.0.1:"), (tmp_path / "server.log").read_text()[-2000:]
        deadline = time.monotonic() + 120
        async with httpx.AsyncClient() as client:
            while True:
                assert server.poll() is None, (tmp_path / "server.log").read_text()[-2000:]
                try:
                    if (await client.get(f"{address}/v1/models")).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                assert time.monotonic() < deadline, "llama-server did not start"
                await asyncio.sleep(0.2)
        counters = Counters()
        post = ResilientPost(http_client(120.0), name="openai", counters=counters, retries=0, backoff_s=0.01,
                             backoff_max_s=0.05, breaker=CircuitBreaker(5, 30.0))
        chat = OpenAIChat(post, base_url=f"{address}/v1", model="gemma-3-270m", max_tokens=24)
        backend = ChatBackend(chat, load_prompts(), counters, max_parallel_calls=1)
        ranker = Ranker(backend, counters=counters)
        two = RankRequest.model_validate({"target": "toilet", "candidates": [VIEWS[0], VIEWS[2]]})
        response = await ranker.rank(two)
        await backend.close()
    finally:
        server.stdin.close()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        log.close()
    # A 270M base model's answers are what they are; the wire, the conversation and the parser
    # must still give a permutation with an honest status.
    assert sorted(response.ranking) == ["north", "south"]
    assert response.llm_calls == 3 and response.backend == "openai:gemma-3-270m"
    assert response.parse.status in ("ok", "repaired", "fallback")
    assert counters.get("parse_status", status=response.parse.status) == 1
