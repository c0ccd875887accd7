"""Contract tests of the chat backends against local HTTP servers that speak the real OpenAI
chat-completions and Gemini generateContent wire formats (the cloud APIs cannot be reached from
here): request shape, the paper's flow end to end, 429/500 with retries and Retry-After, slow
answers and timeouts, the circuit breaker, garbled answers."""

from __future__ import annotations

import pytest

from lgr_common.errors import BackendError
from lgr_common.messages import RankRequest
from lgr_common.metrics import Counters
from lgr_common.store import MemoryStore

from lgr_ranker import Ranker
from lgr_ranker.backends.http import CircuitBreaker
from lgr_ranker.cache import RankCache

from tests.ranker.ranker_support import Script, chat_backend, fake_llm, serving

PROVIDERS = ("openai", "gemini")
VIEWS = [{"id": "north", "objects": ["bed", "pillow"]}, {"id": "east", "objects": ["stove"]},
         {"id": "south", "objects": ["toilet", "sink"]}, {"id": "west", "objects": []}]


def request(**fields) -> RankRequest:
    return RankRequest.model_validate({"target": "toilet", "candidates": VIEWS, **fields})


class Sleeps:
    """Records the backoff delays instead of waiting them out."""

    def __init__(self) -> None:
        self.delays: list[float] = []

    async def __call__(self, seconds: float) -> None:
        self.delays.append(seconds)


@pytest.mark.parametrize("provider", PROVIDERS)
async def test_paper_flow_over_the_wire(provider: str) -> None:
    script = Script()
    async with serving(fake_llm(provider, script)) as url:
        backend = chat_backend(provider, url)
        counters = Counters()
        ranker = Ranker(backend, RankCache(MemoryStore(), 60, counters), counters=counters)
        response = await ranker.rank(request())
        again = await ranker.rank(request())
        await ranker.close()
    assert response.ranking == ["south", "north", "east", "west"]
    assert response.rooms == {"north": "bedroom", "east": "kitchen", "south": "bathroom", "west": "wall"}
    assert response.parse.status == "ok" and response.llm_calls == 5
    assert again.cached and len(script.requests) == 5  # the cached answer asked no model
    prompts = [_turns(provider, r["body"])[-1][1] for r in script.requests]
    assert ('The detected objects are: bed, pillow. Which room category from ["bathroom", "bedroom", '
            '"reception room", "laundry room", "kitchen", "home office", "living room", "wall"] '
            'is most likely?') in prompts
    assert "The detected objects are: nothing. Which room category" in " ".join(prompts)
    # The ranking call is one conversation in the paper's order: each view's classification
    # prompt and the model's answer, in step order, then the paper's ranking prompt.
    turns = _turns(provider, script.requests[-1]["body"])
    assistant = "assistant" if provider == "openai" else "model"
    assert [role for role, _ in turns] == ["user", assistant] * 4 + ["user"]
    assert turns[0][1].startswith("The detected objects are: bed, pillow.") and "**bedroom**" in turns[1][1]
    assert turns[4][1].startswith("The detected objects are: sink, toilet.") and "**bathroom**" in turns[5][1]
    assert turns[-1][1].startswith("Now, could you please list all the selected locations from Step 1")
    assert 'a "toilet" (defined in step 11)' in turns[-1][1] and "All 4 steps must be ranked from 1 to 4" in turns[-1][1]


def _turns(provider: str, body: dict) -> list[tuple[str, str]]:
    if provider == "openai":
        return [(m["role"], m["content"]) for m in body["messages"]]
    return [(c["role"], c["parts"][0]["text"]) for c in body["contents"]]


async def test_openai_request_shape() -> None:
    script = Script()
    async with serving(fake_llm("openai", script)) as url:
        backend = chat_backend("openai", url)
        answer = await backend.client.complete("hello", "be brief")
        await backend.close()
    sent = script.requests[0]
    assert sent["path"] == "/v1/chat/completions"
    assert sent["headers"]["authorization"] == "Bearer sk-test"
    assert sent["body"]["model"] == "test-model" and sent["body"]["temperature"] == 0
    assert sent["body"]["messages"] == [{"role": "system", "content": "be brief"}, {"role": "user", "content": "hello"}]
    assert isinstance(answer, str)


async def test_gemini_request_shape() -> None:
    script = Script()
    async with serving(fake_llm("gemini", script)) as url:
        backend = chat_backend("gemini", url)
        await backend.client.complete("hello", "be brief")
        await backend.close()
    sent = script.requests[0]
    assert sent["path"] == "/v1beta/models/gemini-test:generateContent"
    assert sent["headers"]["x-goog-api-key"] == "g-test" and "key" not in sent["query"]
    assert sent["body"]["contents"] == [{"role": "user", "parts": [{"text": "hello"}]}]
    assert sent["body"]["systemInstruction"] == {"parts": [{"text": "be brief"}]}
    assert sent["body"]["generationConfig"] == {"temperature": 0}


@pytest.mark.parametrize("provider", PROVIDERS)
async def test_compact_style_is_one_call(provider: str) -> None:
    script = Script()
    async with serving(fake_llm(provider, script)) as url:
        backend = chat_backend(provider, url)
        response = await Ranker(backend).rank(request(prompt_style="compact"))
        await backend.close()
    assert len(script.requests) == 1 and response.llm_calls == 1
    assert response.ranking == ["south", "north", "east", "west"]
    assert response.rooms["south"] == "bathroom" and response.parse.status == "ok"


@pytest.mark.parametrize("provider", PROVIDERS)
@pytest.mark.parametrize("status", [429, 500, 503])
async def test_transient_errors_are_retried(provider: str, status: int) -> None:
    script = Script(steps=[status, status])
    sleeps = Sleeps()
    counters = Counters()
    async with serving(fake_llm(provider, script)) as url:
        backend = chat_backend(provider, url, counters=counters, retries=2, sleep=sleeps)
        text = await backend.client.complete("The detected objects are: sink. Which room category from [bathroom] "
                                             "is most likely?")
        await backend.close()
    assert "bathroom" in text and len(script.requests) == 3 and len(sleeps.delays) == 2
    assert counters.get("backend_retries", backend=provider) == 2
    assert counters.get("backend_errors", backend=provider, reason=str(status)) == 2


async def test_retry_after_is_honoured() -> None:
    script = Script(steps=[429], retry_after="0.04")
    sleeps = Sleeps()
    async with serving(fake_llm("openai", script)) as url:
        backend = chat_backend("openai", url, sleep=sleeps)
        await backend.client.complete("hi")
        await backend.close()
    assert sleeps.delays == [0.04]


async def test_backoff_grows_exponentially_with_jitter() -> None:
    from lgr_ranker.backends.http import ResilientPost

    post = ResilientPost(None, name="x", counters=Counters(), backoff_s=1.0, backoff_max_s=5.0)  # type: ignore[arg-type]
    for attempt, ceiling in enumerate((1.0, 2.0, 4.0, 5.0, 5.0)):
        delays = {post.delay(attempt, None) for _ in range(20)}
        assert all(ceiling / 2 <= d <= ceiling for d in delays) and len(delays) > 1
    assert post.delay(0, 30.0) == 5.0  # Retry-After is capped


@pytest.mark.parametrize("provider", PROVIDERS)
async def test_errors_after_the_last_retry_raise_backend_error(provider: str) -> None:
    script = Script(steps=[500] * 30)  # every concurrent classification call fails
    async with serving(fake_llm(provider, script)) as url:
        backend = chat_backend(provider, url, retries=2, sleep=Sleeps())
        with pytest.raises(BackendError, match="failed after 3 attempts; last: HTTP 500"):
            await Ranker(backend).rank(request())
        await backend.close()


async def test_client_errors_are_not_retried() -> None:
    script = Script(steps=[401])
    async with serving(fake_llm("openai", script)) as url:
        backend = chat_backend("openai", url, sleep=Sleeps())
        with pytest.raises(BackendError, match="HTTP 401"):
            await backend.client.complete("hi")
        await backend.close()
    assert len(script.requests) == 1


async def test_slow_answers_time_out_and_are_retried() -> None:
    script = Script(steps=[1.0])  # the first answer takes longer than the timeout
    counters = Counters()
    async with serving(fake_llm("openai", script)) as url:
        backend = chat_backend("openai", url, counters=counters, timeout_s=0.3, sleep=Sleeps())
        await backend.client.complete("hi")
        await backend.close()
    assert len(script.requests) == 2 and counters.get("backend_errors", backend="openai", reason="timeout") == 1


async def test_a_slow_answer_within_the_timeout_is_used() -> None:
    script = Script(steps=[0.2])
    async with serving(fake_llm("gemini", script)) as url:
        backend = chat_backend("gemini", url, timeout_s=5.0)
        response = await Ranker(backend).rank(request(prompt_style="compact"))
        await backend.close()
    assert response.parse.status == "ok" and len(script.requests) == 1


async def test_circuit_breaker_opens_then_lets_a_trial_through() -> None:
    now = [0.0]
    breaker = CircuitBreaker(failures=2, reset_s=10.0, clock=lambda: now[0])
    script = Script(steps=[500] * 4)
    async with serving(fake_llm("openai", script)) as url:
        backend = chat_backend("openai", url, retries=1, breaker=breaker, sleep=Sleeps())
        for _ in range(2):
            with pytest.raises(BackendError):
                await backend.client.complete("hi")
        assert breaker.state == "open" and len(script.requests) == 4
        with pytest.raises(BackendError, match="circuit open") as opened:
            await backend.client.complete("hi")
        assert opened.value.detail["retry_after_s"] == 10.0 and len(script.requests) == 4  # no call went out
        now[0] = 11.0
        assert breaker.state == "half-open"
        await backend.client.complete("hi")  # the trial succeeds
        assert breaker.state == "closed"
        await backend.close()


@pytest.mark.parametrize(("answer", "status"), [
    ("I'd rather not rank these.", "fallback"),
    ("1. bathroom from Step 3", "repaired"),
    ("", "fallback"),
])
async def test_garbled_answers_still_give_a_permutation(answer: str, status: str) -> None:
    script = Script(answer=answer)
    counters = Counters()
    async with serving(fake_llm("openai", script)) as url:
        backend = chat_backend("openai", url, counters=counters)
        response = await Ranker(backend, counters=counters).rank(request())
        await backend.close()
    assert sorted(response.ranking) == sorted(v["id"] for v in VIEWS)
    assert response.parse.status == status
    assert counters.get("parse_status", status=status) == 1
    if status == "fallback":  # the view that shows the target first, then request order
        assert response.ranking == ["south", "north", "east", "west"]
        assert set(response.rooms.values()) == {"unknown"}
        assert counters.get("room_parse_failures", backend="openai:test-model") == 4


async def test_gemini_blocked_prompt_is_an_empty_answer() -> None:
    from starlette.applications import Starlette
    from starlette.responses import JSONResponse
    from starlette.routing import Route

    async def blocked(request):
        return JSONResponse({"promptFeedback": {"blockReason": "SAFETY"}})

    app = Starlette(routes=[Route("/v1beta/models/{model}:generateContent", blocked, methods=["POST"])])
    async with serving(app) as url:
        backend = chat_backend("gemini", url)
        response = await Ranker(backend).rank(request(prompt_style="compact"))
        await backend.close()
    assert response.parse.status == "fallback" and response.ranking[0] == "south"
