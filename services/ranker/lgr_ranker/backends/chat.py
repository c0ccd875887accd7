"""The paper's prompt flow over any chat model (`openai`, `gemini`), with parsing and repair.

`paper` style, the paper's prompts word for word as one multi-turn chat: one classification
call per distinct object set ("The detected objects are: {od}. Which room category from {rlc}
is most likely?"), run concurrently; then one ranking call (skipped for a single candidate)
that sends the conversation in the paper's order, each view's classification prompt followed
by the model's own answer, then the paper's ranking prompt; its answer holds Step 11 (the rooms
restated), Step 12 (the most likely room) and Step 13 (the ranking). `compact`: one call
answering rooms and ranking as JSON. With `Query.debug`, the outcome carries every raw answer.
Answers are read by `lgr_ranker.parsing`; every repair and fallback is logged
and counted. Results are assembled by candidate index, never by arrival order, so concurrent
calls cannot change the answer.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
from typing import Protocol

from lgr_common.messages.ranking import ParseInfo
from lgr_common.metrics import Counters

from lgr_ranker import parsing
from lgr_ranker.prompts import PromptBook
from lgr_ranker.query import Query, RankOutcome, StepText

log = logging.getLogger(__name__)
UNKNOWN_ROOM = "unknown"
"""The room of a candidate whose classification answer names no category."""


class ChatClient(Protocol):
    name: str
    """`<provider>:<model>`."""

    async def complete(self, prompt: str, system: str = "") -> str: ...
    async def chat(self, turns: list[dict[str, str]], system: str = "") -> str:
        """One answer to user/assistant turns, the last one the user's."""
        ...
    async def close(self) -> None: ...


class ChatBackend:
    def __init__(self, client: ChatClient, prompts: PromptBook, counters: Counters | None = None, *,
                 max_parallel_calls: int = 8) -> None:
        self.client = client
        self.name = client.name
        self.prompts = prompts
        self.fingerprint = hashlib.sha256(f"{client.name}|{prompts.digest}".encode()).hexdigest()[:16]
        self.counters = counters or Counters()
        self._parallel = asyncio.Semaphore(max_parallel_calls)

    @property
    def ready(self) -> bool:
        return True

    async def warm_up(self) -> None:
        """Nothing to load; the first call tells whether the server answers."""

    async def close(self) -> None:
        await self.client.close()

    async def _call(self, prompt: str, system: str) -> str:
        async with self._parallel:
            return await self.client.complete(prompt, system)

    async def _chat(self, turns: list[dict[str, str]], system: str) -> str:
        async with self._parallel:
            return await self.client.chat(turns, system)

    async def rank(self, query: Query) -> RankOutcome:
        if query.style == "compact":
            return await self._rank_compact(query)
        return await self._rank_paper(query)

    async def _rank_paper(self, query: Query) -> RankOutcome:
        prompts = self.prompts["paper"]
        object_sets = list(dict.fromkeys(c.objects for c in query.candidates))
        answers = await asyncio.gather(*(
            self._call(prompts.classify_prompt(objects, query.room_categories), prompts.system)
            for objects in object_sets))
        room_of: dict[tuple[str, ...], str] = {}
        answer_of = dict(zip(object_sets, answers))
        unread = 0
        for objects, answer in zip(object_sets, answers):
            room = parsing.parse_room(answer, query.room_categories)
            if room is None:
                unread += 1
                self.counters.inc("room_parse_failures", backend=self.name)
                log.warning("%s: no room category in the answer %r", self.name, answer[:200])
            room_of[objects] = room or UNKNOWN_ROOM
        rooms = tuple(room_of[c.objects] for c in query.candidates)
        raw = tuple(StepText("classify", answer_of[c.objects], c.id) for c in query.candidates) if query.debug else ()
        calls = len(object_sets)
        if len(query.candidates) == 1:
            return RankOutcome(order=(0,), rooms=rooms, parse=ParseInfo(status="ok", detail="one candidate"),
                               llm_calls=calls, raw=raw)
        conversation = prompts.conversation(query, [answer_of[c.objects] for c in query.candidates])
        answer = await self._chat(conversation, prompts.system)
        parsed = parsing.read_paper_ranking(answer, len(query.candidates), rooms, query.room_categories)
        if unread:
            parsed.note(f"{unread} classification answer(s) named no room")
        return self._outcome(query, parsed, rooms, calls + 1, answer,
                             raw + ((StepText("rank", answer),) if query.debug else ()))

    async def _rank_compact(self, query: Query) -> RankOutcome:
        prompts = self.prompts["compact"]
        answer = await self._call(prompts.rank_prompt(query), prompts.system)
        found, parsed = parsing.read_compact(answer, len(query.candidates), query.room_categories)
        rooms = tuple(found.get(i, UNKNOWN_ROOM) for i in range(len(query.candidates)))
        if len(found) < len(rooms):
            self.counters.inc("room_parse_failures", len(rooms) - len(found), backend=self.name)
            parsed.note(f"{len(rooms) - len(found)} room(s) missing from the answer")
        return self._outcome(query, parsed, rooms, 1, answer, (StepText("compact", answer),) if query.debug else ())

    def _outcome(self, query: Query, parsed: parsing.ParsedRanking, rooms: tuple[str, ...], calls: int,
                 answer: str, raw: tuple[StepText, ...] = ()) -> RankOutcome:
        known = tuple("" if r == UNKNOWN_ROOM else r for r in rooms)
        order, info = parsing.complete(parsed, query, known)
        if info.status != "ok":
            log.warning("%s: ranking %s (%s); answer was %r", self.name, info.status, info.detail, answer[:300])
        return RankOutcome(order=order, rooms=rooms, parse=info, llm_calls=calls, raw=raw)
