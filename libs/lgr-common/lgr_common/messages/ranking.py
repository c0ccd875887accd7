"""The ranker's REST contract (`POST /v1/rank`, DESIGN §5), shared by the ranker and its clients."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, StringConstraints, field_validator, model_validator

from lgr_common.messages.base import Model

PAPER_ROOM_CATEGORIES: tuple[str, ...] = (
    "bathroom",
    "bedroom",
    "reception room",
    "laundry room",
    "kitchen",
    "home office",
    "living room",
    "wall",
)
"""The paper's room list (`rlc` in its prompts)."""

MAX_CANDIDATES = 32
FULL_FRONTIER_CELLS = 200
"""Frontier cells (0.05 m each: 10 m of frontier) at which an exploration term saturates: the
embedding ranker's `min(1, frontier_cells / 200)` and the navigator's per-frontier one."""
PromptStyle = Literal["paper", "compact"]
ParseStatus = Literal["ok", "repaired", "fallback"]
Word = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=64)]


class RankCandidate(Model):
    id: Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=64)]
    objects: Annotated[list[Word], Field(max_length=256)] = Field(default_factory=list)
    heading_deg: Annotated[float, Field(allow_inf_nan=False)] | None = None
    frontier_cells: Annotated[int, Field(ge=0)] | None = None
    """The robot's own map: how many frontier cells lie in this candidate's direction (the
    mapper counts the cells of the frontiers whose representative falls in a view's sector),
    i.e. how much unexplored space it leads to. None: not known (a client that has no map)."""


class RankRequest(Model):
    target: Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=100)]
    candidates: Annotated[list[RankCandidate], Field(min_length=1, max_length=MAX_CANDIDATES)]
    room_categories: Annotated[list[Word], Field(min_length=1, max_length=64)] = Field(
        default_factory=lambda: list(PAPER_ROOM_CATEGORIES)
    )
    rrf_k: Annotated[float, Field(ge=0, le=1000)] = 0.0
    """Reciprocal rank 1/(k+r), r = 1 for the best; 0 reproduces the paper."""
    prompt_style: PromptStyle | None = None
    """`paper` (the paper's two prompts) or `compact` (one call); None: the server's default."""
    request_id: Annotated[str, StringConstraints(min_length=1, max_length=128)] | None = None
    """Optional idempotency key."""

    @model_validator(mode="after")
    def _unique_ids(self) -> RankRequest:
        ids = [c.id for c in self.candidates]
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        if duplicates:
            raise ValueError(f"candidate ids must be unique; repeated: {duplicates}")
        return self

    @field_validator("room_categories")
    @classmethod
    def _unique_rooms(cls, rooms: list[str]) -> list[str]:
        if len({r.lower() for r in rooms}) != len(rooms):
            raise ValueError("room categories must be unique")
        return rooms


class ParseInfo(Model):
    status: ParseStatus
    detail: str = ""


class RankResponse(Model):
    ranking: list[str]
    """A permutation of the candidate ids, best first."""
    scores: dict[str, float]
    """Reciprocal-rank score of each candidate."""
    rooms: dict[str, str]
    """The room category each candidate was classified into."""
    knowledge: dict[str, float] | None = None
    """`POST /v2/rank` only (None, and absent from the body, on `/v1/rank`, whose clients reject
    unknown fields): the backend's belief that the target lies in each candidate's direction,
    P(target | candidate), summing to 1 over the candidates. Knowledge only: the exploration term
    (`frontier_cells`) that orders `ranking` is not in it. A backend that only orders candidates
    (the chat backends) answers its ranking as `rank_distribution` (reciprocal ranks, normalised)."""
    backend: str
    parse: ParseInfo
    cached: bool = False
    llm_calls: Annotated[int, Field(ge=0)] = 0
    latency_ms: Annotated[float, Field(ge=0)] = 0.0
    request_id: str | None = None


def reciprocal_scores(order: list[int] | tuple[int, ...], k: float = 0.0) -> list[float]:
    """The reciprocal rank 1/(k + r) of each candidate (in candidate order), given the best-first
    `order`, a permutation of the candidate indices."""
    scores = [0.0] * len(order)
    for rank, i in enumerate(order, start=1):
        scores[i] = reciprocal_rank(rank, k)
    return scores


def rank_distribution(n: int, order: list[int] | tuple[int, ...], k: float = 0.0) -> list[float]:
    """`reciprocal_scores` of `n` candidates normalised to sum to 1: the `knowledge` of a ranking
    that carries no magnitudes."""
    scores = reciprocal_scores(order, k)
    total = sum(scores)
    return [s / total for s in scores] if total > 0 else [1.0 / n] * n


def knowledge_distribution(values: list[float] | tuple[float, ...], temperature: float) -> list[float]:
    """softmax(values / temperature): a backend's knowledge scores as P(target | candidate)."""
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature!r}")
    top = max(values)
    weights = [math.exp((v - top) / temperature) for v in values]
    total = sum(weights)
    return [w / total for w in weights]


def reciprocal_rank(rank: int, k: float = 0.0) -> float:
    """The paper's reciprocal-rank score of a 1-based rank: 1 / (k + rank)."""
    if rank < 1:
        raise ValueError(f"ranks start at 1, got {rank}")
    return 1.0 / (k + rank)
