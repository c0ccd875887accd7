"""The normalised form of a ranking request that backends, prompts, parsing and the cache see.

Normalising first makes the cache key and the answer the same for requests that differ only in
spelling: labels are split at camelCase, `_`/`-` become spaces, case and whitespace are folded,
and each candidate's objects become a sorted set (the prompt lists them in that order, so a
fresh answer and a cached one agree). Candidate order is kept: it numbers the paper's steps and
breaks ties. `request_id` and `rrf_k` are not part of a query (the scores are recomputed from
the ranking), so they never split the cache.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from lgr_common.messages.ranking import ParseInfo, PromptStyle, RankRequest

_CAMEL = re.compile(r"(?<=[a-z0-9])(?=[A-Z])")
_SEPARATORS = re.compile(r"[\s_\-]+")


def normalise_label(text: str) -> str:
    """`FloorPlan`, `floor_plan`, ` Floor  plan ` -> `floor plan`."""
    return _SEPARATORS.sub(" ", _CAMEL.sub(" ", text)).strip().lower()


@dataclass(frozen=True)
class Candidate:
    id: str
    objects: tuple[str, ...]
    frontier_cells: int | None = None
    """From the request (the robot's map, not the model): see `RankCandidate.frontier_cells`."""


@dataclass(frozen=True)
class Query:
    target: str
    candidates: tuple[Candidate, ...]
    room_categories: tuple[str, ...]
    style: PromptStyle
    debug: bool = False
    """Keep the model's raw answers (`RankOutcome.raw`); not part of the cache key."""

    def material(self) -> dict[str, object]:
        """Everything that determines the answer, as JSON-ready values (for the cache key)."""
        return {
            "target": self.target,
            "candidates": [[c.id, list(c.objects)] + ([] if c.frontier_cells is None else [c.frontier_cells])
                           for c in self.candidates],
            "rooms": list(self.room_categories),
            "style": self.style,
        }

    def mentions_target(self, index: int) -> bool:
        return self.target in self.candidates[index].objects


def normalise(request: RankRequest, default_style: PromptStyle) -> Query:
    return Query(
        target=normalise_label(request.target) or request.target.strip().lower(),
        candidates=tuple(
            Candidate(c.id, tuple(sorted({normalise_label(o) for o in c.objects} - {""})), c.frontier_cells)
            for c in request.candidates
        ),
        room_categories=tuple(r.strip() for r in request.room_categories),
        style=request.prompt_style or default_style,
    )


@dataclass(frozen=True)
class StepText:
    """One raw model answer of a chat backend: which step (`classify`, `rank`, `compact`, ...)
    and, for a classification, which candidate it was asked for."""

    step: str
    text: str
    candidate: str | None = None


@dataclass(frozen=True)
class RankOutcome:
    """What a backend answers for a query: candidate indexes best first (a permutation), the
    room category of each candidate (in candidate order), how the answer was parsed, and how
    many model calls it took."""

    order: tuple[int, ...]
    rooms: tuple[str, ...]
    parse: ParseInfo
    llm_calls: int
    raw: tuple[StepText, ...] = ()
    """The model's raw answers, in the order asked (only when the query asked for debug)."""
    knowledge: tuple[float, ...] | None = None
    """P(target | candidate) in candidate order, summing to 1 (`RankResponse.knowledge`); None
    for a backend that only orders candidates (the core then answers `rank_distribution`)."""

    def __post_init__(self) -> None:
        if sorted(self.order) != list(range(len(self.rooms))):
            raise ValueError(f"order {self.order} is not a permutation of {len(self.rooms)} candidates")
        if self.knowledge is not None and (len(self.knowledge) != len(self.rooms)
                                           or abs(sum(self.knowledge) - 1.0) > 1e-6
                                           or min(self.knowledge) < 0):
            raise ValueError(f"knowledge {self.knowledge} is not a distribution over {len(self.rooms)} candidates")
