"""What the ranker's tests share: the embedding backend loaded once, real HTTP servers on free
ports (uvicorn in the test's loop), and scripted language-model servers that speak the real
OpenAI chat-completions and Gemini generateContent wire formats."""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path

import uvicorn
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route

from lgr_common.metrics import Counters

from lgr_ranker.backends.chat import ChatBackend
from lgr_ranker.backends.embedding import EmbeddingBackend
from lgr_ranker.backends.gemini import GeminiChat
from lgr_ranker.backends.http import CircuitBreaker, ResilientPost, http_client
from lgr_ranker.backends.openai import OpenAIChat
from lgr_ranker.prompts import load_prompts

from tests.conftest import free_port

DATA = Path(__file__).parent / "data"
PAPER_ROOMS = ("bathroom", "bedroom", "reception room", "laundry room", "kitchen", "home office", "living room", "wall")


class _QuietServer(uvicorn.Server):
    @contextlib.contextmanager
    def capture_signals(self):  # the test process keeps its own signal handlers
        yield


@contextlib.asynccontextmanager
async def serving(app, port: int | None = None) -> AsyncIterator[str]:
    """Serve an ASGI app on a free loopback port for the body of the block; yields its URL."""
    port = port or free_port()
    server = _QuietServer(uvicorn.Config(app, host="127.0.0.1", port=port, log_config=None, access_log=False,
                                         lifespan="on"))
    task = asyncio.create_task(server.serve())
    while not server.started:
        if task.done():
            task.result()
        await asyncio.sleep(0.01)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        await asyncio.wait_for(task, 10)


# A scripted language model: answers the paper's prompts from a keyword table, so the whole
# flow (classification answers -> ranking prompt -> ranking answer) runs over the real wire.

KEYWORDS = {"toilet": "bathroom", "sink": "bathroom", "bed": "bedroom", "stove": "kitchen", "sofa": "living room",
            "desk": "home office", "washing machine": "laundry room", "nothing": "wall"}
PREFERENCE = ("bathroom", "laundry room", "bedroom", "kitchen", "living room", "home office", "reception room", "wall")


def _room_of(objects: str) -> str:
    return next((r for k, r in KEYWORDS.items() if k in objects), "living room")


def scripted_answer(turns: list[tuple[str, str]]) -> str:
    """What a helpful model would say to the packaged prompts: `turns` are (role, text) of the
    conversation, the last one the user's."""
    prompt = turns[-1][1]
    if prompt.startswith("The detected objects are:"):
        objects = prompt.split(":", 1)[1].split(". Which", 1)[0]
        return f"The most likely room category is **{_room_of(objects)}**."
    if '"rooms"' in prompt:  # compact style
        steps = re.findall(r"^Step (\d+): (.*)$", prompt, re.MULTILINE)
        rooms = {k: _room_of(od) for k, od in steps}
        ranking = sorted(rooms, key=lambda k: (PREFERENCE.index(rooms[k]), int(k)))
        return "```json\n" + json.dumps({"rooms": rooms, "ranking": [int(k) for k in ranking]}) + "\n```"
    # The paper's ranking prompt: the rooms are the model's own earlier answers (Steps 1..N).
    answers = [text for role, text in turns[:-1] if role in ("assistant", "model")]
    if not answers:
        return "Hello."
    rooms = [next((r for r in PREFERENCE if f"**{r}**" in a), "living room") for a in answers]
    ranked = sorted(enumerate(rooms, 1), key=lambda s: (PREFERENCE.index(s[1]), s[0]))
    return ("\n".join(f"Step {k}: {room}" for k, room in enumerate(rooms, 1)) + "\n\n" + ranked[0][1] + "\n\n"
            + "\n".join(f"{i}. {room} from Step {k}" for i, (k, room) in enumerate(ranked, 1)))


@dataclass
class Script:
    """How the fake server answers, in order: an int status (with a JSON error body), a float
    delay in seconds before answering normally, or "ok"; "ok" once the script runs out.
    `retry_after` is sent with 429 and 503 answers."""

    steps: list[object] = field(default_factory=list)
    retry_after: str | None = None
    requests: list[dict] = field(default_factory=list)
    answer: object = None
    """A fixed answer text instead of the scripted model's."""

    def next(self) -> object:
        return self.steps.pop(0) if self.steps else "ok"


def _turns(body: dict, provider: str) -> list[tuple[str, str]]:
    if provider == "openai":
        return [(m["role"], m["content"]) for m in body["messages"] if m["role"] != "system"]
    return [(c["role"], c["parts"][0]["text"]) for c in body["contents"]]


def fake_llm(provider: str, script: Script) -> Starlette:
    """An OpenAI-compatible (`provider="openai"`) or Gemini server driven by `script`."""

    async def answer(request: Request) -> Response:
        body = await request.json()
        script.requests.append({"path": request.url.path, "query": dict(request.query_params),
                                "headers": dict(request.headers), "body": body})
        step = script.next()
        if isinstance(step, int):
            headers = {"Retry-After": script.retry_after} if script.retry_after and step in (429, 503) else {}
            return JSONResponse({"error": {"code": step, "message": "scripted failure", "status": "UNAVAILABLE"}},
                                status_code=step, headers=headers)
        if isinstance(step, float):
            await asyncio.sleep(step)
        text = script.answer if script.answer is not None else scripted_answer(_turns(body, provider))
        if provider == "openai":
            return JSONResponse({"id": "chatcmpl-1", "object": "chat.completion", "model": body["model"],
                                 "choices": [{"index": 0, "finish_reason": "stop",
                                              "message": {"role": "assistant", "content": text}}],
                                 "usage": {"prompt_tokens": 10, "completion_tokens": 10, "total_tokens": 20}})
        return JSONResponse({"candidates": [{"content": {"role": "model", "parts": [{"text": text}]},
                                             "finishReason": "STOP", "index": 0}],
                             "usageMetadata": {"promptTokenCount": 10, "candidatesTokenCount": 10},
                             "modelVersion": "gemini-2.0-flash"})

    routes = [Route("/v1/chat/completions", answer, methods=["POST"]),
              Route("/v1beta/models/{model}:generateContent", answer, methods=["POST"])]
    return Starlette(routes=routes)


def chat_backend(provider: str, url: str, *, counters: Counters | None = None, retries: int = 2,
                 timeout_s: float = 5.0, breaker: CircuitBreaker | None = None, sleep=None) -> ChatBackend:
    counters = counters or Counters()
    post = ResilientPost(http_client(timeout_s), name=provider, counters=counters, retries=retries, backoff_s=0.01,
                         backoff_max_s=0.05, breaker=breaker or CircuitBreaker(5, 30.0),
                         **({"sleep": sleep} if sleep else {}))
    if provider == "openai":
        client = OpenAIChat(post, base_url=f"{url}/v1", model="test-model", api_key="sk-test")
    else:
        client = GeminiChat(post, base_url=url, model="gemini-test", api_key="g-test")
    return ChatBackend(client, load_prompts(), counters)


def fresh_embedding(loaded: EmbeddingBackend) -> EmbeddingBackend:
    """A backend sharing `loaded`'s model but with an empty text cache."""
    backend = EmbeddingBackend(lambda: loaded._ensure_loaded(), loaded.texts, room_weight=loaded.room_weight)
    return backend
