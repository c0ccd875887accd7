"""The REST API's request and response: the contract's `RankRequest`/`RankResponse` plus an
opt-in `debug` (DESIGN §5 is unchanged for every client that does not ask for it).

With `"debug": true` the answer carries, for chat backends, the raw model text of each step
(each view's classification answer, then the ranking answer; `compact`: its one answer), so a
user can see why a view ranked where it did. A debug request is always computed, never answered
from the cache (a cached answer has no model text); its answer is cached as usual. Backends
without a model text (`embedding`) answer `steps: []`.
"""

from __future__ import annotations

from typing import Literal

from pydantic import ConfigDict, Field

from lgr_common.messages import ranking as contract
from lgr_common.messages.base import Model
from lgr_common.messages.ranking import PromptStyle

EXAMPLE_REQUEST = {
    "target": "<target>",
    "candidates": [{"id": "v0", "objects": ["<object>", "<object>"]}, {"id": "v1", "objects": []}],
    "debug": True,
}
EXAMPLE_RESPONSE = {
    "ranking": ["v0", "v1"], "scores": {"v0": 1.0, "v1": 0.5}, "rooms": {"v0": "bedroom", "v1": "wall"},
    "backend": "openai:gpt-4o-mini", "parse": {"status": "ok", "detail": ""}, "cached": False, "llm_calls": 3,
    "latency_ms": 812.4, "request_id": None,
    "debug": {"prompt_style": "paper", "steps": [
        {"step": "classify", "candidate": "v0", "text": "bedroom"},
        {"step": "classify", "candidate": "v1", "text": "wall"},
        {"step": "rank", "candidate": None,
         "text": "Step 1: bedroom\nStep 2: wall\n\nbedroom\n\n1. bedroom from Step 1\n2. wall from Step 2"}]},
}


class RankRequest(contract.RankRequest):
    """The contract's `RankRequest` and `debug`. Same class name, so the OpenAPI document keeps
    the contract's schema names (`RankRequest`, `RankResponse`)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [EXAMPLE_REQUEST]})

    debug: bool = False
    """Return the raw model text of each step (chat backends); computed afresh, not from the cache."""


class StepAnswer(Model):
    step: Literal["classify", "rank", "compact"] | str
    """`classify` (one per candidate, the paper's per-view prompt), `rank` (the paper's ranking
    prompt: Steps 11-13), `compact` (the one call of that style)."""
    candidate: str | None = None
    """The candidate a classification answer was asked for."""
    text: str


class DebugInfo(Model):
    prompt_style: PromptStyle
    steps: list[StepAnswer] = Field(default_factory=list)


class RankResponse(contract.RankResponse):
    """The contract's `RankResponse` and, only when the request asked for it, `debug`."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [EXAMPLE_RESPONSE]})

    debug: DebugInfo | None = None


def wire_json(response: contract.RankResponse, version: int = 2) -> str:
    """A response as `/v{version}/rank` answers it: `/v1` without `knowledge` (its clients reject
    unknown fields), neither with a `debug` key unless the request asked for one."""
    exclude = set() if version >= 2 else {"knowledge"}
    if getattr(response, "debug", None) is None and "debug" in type(response).model_fields:
        exclude.add("debug")
    return response.model_dump_json(exclude=exclude or None)


RankerRequest = RankRequest
"""The ranker's own request (the contract's plus `debug`), by a name that cannot be mistaken."""
RankerResponse = RankResponse
