"""Reading what a language model answered, and always ending with a permutation.

The ranking answer (paper style: "1. bathroom from Step 3" lines) is read by the first of these
that finds anything, after dropping `<think>` blocks:

1. JSON anywhere in the answer (a fenced block or a bare array/object): a list of step numbers,
   of "Step K" strings, of objects with a `step` field, or such a list under `ranking`.
2. "Step K" references (also "Steps 3 and 5", "step #3", "Step 7 (living room)"): from list
   lines (`1.`, `-`, `*`, `|` table rows) when the answer has any, else from the whole text.
3. Bare numbers: the number after each list enumerator ("1. 7"), else every integer in 1..N
   ("7, 3, 1" / "7 > 3 > 1").
4. Room names only ("1. bathroom"): each named room stands for the steps classified as that
   room, in step order (status `repaired`: the steps were inferred).

References out of range and repeats are ignored (and mentioned in `detail`). Then:
`ok` when every candidate was ranked; `repaired` when some were: the rest follow in the
backend's own room order (a missing step goes where the first ranked step of the same room
went, rooms the model never ranked last), ties by candidate order; `fallback` when nothing
was readable: `fallback_order` (candidates whose objects name the target first, then candidate
order).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from lgr_common.messages.ranking import ParseInfo

from lgr_ranker.query import Query

_THINK = re.compile(r"<think>.*?(</think>|$)", re.IGNORECASE | re.DOTALL)
_FENCE = re.compile(r"```[a-zA-Z]*\s*\n?(.*?)```", re.DOTALL)
_LIST_ITEM = re.compile(r"^\s*(?:[-*•+]|\d{1,3}\s*[.):\]]|#\d{1,3}[.:)]?|\|)\s*")
_ENUMERATED = re.compile(r"^\s*(?:\*\*)?\s*(?:rank\s*)?#?\d{1,3}\s*[.):\]]\s*(?:\*\*)?\s*", re.IGNORECASE)
_STEP_REF = re.compile(r"\bsteps?\s*#?\s*(\d{1,3}(?:\s*(?:,|and|&|/|or)\s*(?:steps?\s*)?\d{1,3})*)", re.IGNORECASE)
_LABEL = re.compile(r"^\s*[A-Za-z]+(?: [A-Za-z]+)?\s*:")
_NUMBERS_ONLY = re.compile(r"[\d\s,;>=→/|()\[\].\-]+")
_INT = re.compile(r"(?<![\d.])\d{1,3}(?![\d.]*\d)")


@dataclass
class ParsedRanking:
    """Step indexes (0-based) as the answer gave them, unique and in range."""

    steps: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    inferred: bool = False
    """The steps were inferred (from room names), not named by the model."""

    def add(self, number: int, n: int) -> None:
        if not 1 <= number <= n:
            self.note(f"ignored step {number} (out of 1..{n})")
        elif number - 1 in self.steps:
            self.note(f"ignored repeated step {number}")
        else:
            self.steps.append(number - 1)

    def note(self, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)


def strip_thinking(text: str) -> str:
    return _THINK.sub("", text or "")


def read_ranking(text: str, n: int, rooms: Sequence[str] = (), categories: Sequence[str] = ()) -> ParsedRanking:
    """The steps an answer ranks, best first (see the module docstring for the rules).
    `rooms` are the room of each step (for answers that name rooms only) out of `categories`."""
    text = strip_thinking(text)
    for reader in (_from_json, _from_step_refs, _from_numbers):
        parsed = reader(text, n)
        if parsed is not None and parsed.steps:
            return parsed
    return _from_room_names(text, n, rooms, categories or rooms)


def _json_values(text: str) -> list[object]:
    """Every JSON value found in fenced blocks, or else the first bare array/object."""
    values: list[object] = []
    for block in _FENCE.findall(text):
        try:
            values.append(json.loads(block))
        except ValueError:
            pass
    if values:
        return values
    decoder = json.JSONDecoder()
    for match in re.finditer(r"[\[{]", text):
        try:
            value, _ = decoder.raw_decode(text, match.start())
        except ValueError:
            continue
        values.append(value)
        break
    return values


def _steps_in(value: object) -> list[object] | None:
    if isinstance(value, dict):
        for key in ("ranking", "order", "steps", "rank", "ranked_steps"):
            if isinstance(value.get(key), list):
                return value[key]
        return None
    return value if isinstance(value, list) else None


def _from_json(text: str, n: int) -> ParsedRanking | None:
    for value in _json_values(text):
        items = _steps_in(value)
        if not items:
            continue
        parsed = ParsedRanking()
        for item in items:
            if isinstance(item, dict):
                item = next((item[k] for k in ("step", "id", "index") if k in item), None)
            if isinstance(item, bool):
                continue
            if isinstance(item, int):
                parsed.add(item, n)
            elif isinstance(item, str):
                numbers = _STEP_REF.findall(item) or ([item.strip()] if item.strip().isdigit() else [])
                for group in numbers:
                    for number in re.findall(r"\d+", group):
                        parsed.add(int(number), n)
        if parsed.steps:
            parsed.note("read from JSON")
            return parsed
    return None


def _refs(groups: list[str], n: int, parsed: ParsedRanking) -> None:
    for group in groups:
        for number in re.findall(r"\d+", group):
            parsed.add(int(number), n)


def _from_step_refs(text: str, n: int) -> ParsedRanking | None:
    parsed = ParsedRanking()
    items = [line for line in text.splitlines() if _LIST_ITEM.match(line) and _STEP_REF.search(line)]
    if items:
        # One list line ranks what it names first; later mentions on it are explanation
        # ("2. laundry room from Step 8 - unlike Step 5").
        for line in items:
            _refs(_STEP_REF.findall(line)[:1], n, parsed)
    else:
        _refs(_STEP_REF.findall(text), n, parsed)
    return parsed


def _from_numbers(text: str, n: int) -> ParsedRanking | None:
    parsed = ParsedRanking()
    lines = [line for line in text.splitlines() if line.strip()]
    enumerated = [line for line in lines if _ENUMERATED.match(line)]
    if len(enumerated) >= 2:
        for line in enumerated:
            rest = _ENUMERATED.sub("", line, count=1)
            found = _INT.findall(rest)
            if found:
                parsed.add(int(found[0]), n)
        if parsed.steps:
            parsed.note("read from numbered lines")
            return parsed
    # An answer of numbers only ("7, 3, 1, 2", "Answer: 7 > 3 > 1"); prose with stray numbers is not read.
    if _NUMBERS_ONLY.fullmatch(_LABEL.sub("", text, count=1)):
        for number in _INT.findall(text):
            parsed.add(int(number), n)
        parsed.note("read from bare numbers")
    return parsed


def _room_pattern(room: str) -> re.Pattern[str]:
    words = [re.escape(w) for w in re.split(r"[\s_\-]+", room.strip()) if w]
    return re.compile(r"(?<![A-Za-z])" + r"[\s_\-]*".join(words) + r"(?:s|es)?(?![A-Za-z])", re.IGNORECASE)


def room_mentions(text: str, categories: Sequence[str]) -> list[tuple[int, str]]:
    """(position, category) of every mention, in text order; a longer category wins where two
    overlap ("living room" over "room")."""
    found: list[tuple[int, int, str]] = []
    for category in categories:
        for match in _room_pattern(category).finditer(text):
            found.append((match.start(), match.end(), category))
    found.sort(key=lambda f: (f[0], -(f[1] - f[0])))
    mentions, end = [], -1
    for start, stop, category in found:
        if start >= end:
            mentions.append((start, category))
            end = stop
    return mentions


def _from_room_names(text: str, n: int, rooms: Sequence[str], categories: Sequence[str]) -> ParsedRanking:
    parsed = ParsedRanking()
    if not rooms:
        return parsed
    for _, category in room_mentions(text, categories):
        for index, room in enumerate(rooms[:n]):
            if room.lower() == category.lower() and index not in parsed.steps:
                parsed.steps.append(index)
    if parsed.steps:
        parsed.inferred = True
        parsed.note("steps inferred from room names")
    return parsed


_STEP_LISTING = re.compile(r"^\s*(?:[-*•+]\s*)?(?:\*\*)?\s*step\s*#?\s*(\d{1,3})\s*(?:\*\*)?\s*[:=\-–]\s*(.*)$",
                           re.IGNORECASE)


@dataclass
class PaperAnswer:
    """The paper's ranking answer in its three parts: Step 11 ("Step K: room" lines: the rooms
    the model restates), Step 12 (the most likely room for the target) and Step 13 (the
    ranking text, read by `read_ranking`)."""

    listed: dict[int, str]
    """Step number (1-based) -> the room category named on its "Step K:" line."""
    most_likely: str | None
    ranking: str


def split_paper_answer(text: str, categories: Sequence[str]) -> PaperAnswer:
    """Step 11's "Step K: room" lines are taken out (they would read as a ranking in step
    order); the first room named on a line before the first enumerated line that remains is
    Step 12's answer; what remains is the ranking."""
    text = strip_thinking(text)
    listed: dict[int, str] = {}
    rest: list[str] = []
    for line in text.splitlines():
        match = _STEP_LISTING.match(line)
        if match:
            mentions = room_mentions(match.group(2), categories)
            if mentions:
                listed.setdefault(int(match.group(1)), mentions[0][1])
            continue
        rest.append(line)
    most_likely = None
    for line in rest:
        if _ENUMERATED.match(line):
            break
        mentions = room_mentions(line, categories)
        if mentions:
            most_likely = mentions[0][1]
            break
    return PaperAnswer(listed=listed, most_likely=most_likely, ranking="\n".join(rest))


def read_paper_ranking(text: str, n: int, rooms: Sequence[str], categories: Sequence[str]) -> ParsedRanking:
    """Step 13 of a paper-style answer: the ranking read from what remains once Step 11's
    listing is taken out; when nothing remains to read (a model that answered the ranking as
    "Step K: room" lines), from the whole answer."""
    parsed = read_ranking(split_paper_answer(text, categories).ranking, n, rooms, categories)
    if not parsed.steps:
        parsed = read_ranking(text, n, rooms, categories)
    return parsed


def parse_room(text: str, categories: Sequence[str]) -> str | None:
    """The room category a classification answer names: a JSON `room` field, else the first
    category mentioned. None when it names none."""
    text = strip_thinking(text)
    for value in _json_values(text):
        if isinstance(value, dict):
            for key in ("room", "room_category", "category", "answer"):
                if isinstance(value.get(key), str):
                    mentions = room_mentions(value[key], categories)
                    if mentions:
                        return mentions[0][1]
    mentions = room_mentions(text, categories)
    return mentions[0][1] if mentions else None


def read_compact(text: str, n: int, categories: Sequence[str]) -> tuple[dict[int, str], ParsedRanking]:
    """The compact style's JSON answer: rooms by step index, and the ranking. Without usable
    JSON, the ranking is read like a paper-style answer and rooms stay unknown."""
    text = strip_thinking(text)
    rooms: dict[int, str] = {}
    for value in _json_values(text):
        if not isinstance(value, dict):
            continue
        raw = value.get("rooms")
        pairs = raw.items() if isinstance(raw, dict) else enumerate(raw, start=1) if isinstance(raw, list) else ()
        for key, room in pairs:
            step = _step_number(key)
            mentions = room_mentions(room, categories) if isinstance(room, str) else []
            if step is not None and 1 <= step <= n and mentions:
                rooms.setdefault(step - 1, mentions[0][1])
        break
    step_rooms = [rooms.get(i, "") for i in range(n)]
    return rooms, read_ranking(text, n, step_rooms, categories)


def _step_number(key: object) -> int | None:
    if isinstance(key, int) and not isinstance(key, bool):
        return key
    if isinstance(key, str):
        digits = re.findall(r"\d+", key)
        return int(digits[0]) if digits else None
    return None


def fallback_order(query: Query) -> list[int]:
    """The documented order when nothing can be read: candidates whose objects name the target
    first, then candidate order."""
    n = len(query.candidates)
    return sorted(range(n), key=lambda i: (not query.mentions_target(i), i))


def complete(parsed: ParsedRanking, query: Query, rooms: Sequence[str]) -> tuple[tuple[int, ...], ParseInfo]:
    """A full permutation from what was read, with its parse status and detail."""
    n = len(query.candidates)
    notes = list(parsed.notes)
    if not parsed.steps:
        return tuple(fallback_order(query)), ParseInfo(status="fallback", detail="; ".join(
            ["no ranking found in the answer", "target mentions first, then candidate order", *notes]))
    order = list(parsed.steps)
    missing = [i for i in range(n) if i not in order]
    if not missing:
        status = "repaired" if parsed.inferred else "ok"
        return tuple(order), ParseInfo(status=status, detail="; ".join(notes))
    room_rank: dict[str, int] = {}
    for position, index in enumerate(order):
        room_rank.setdefault(rooms[index].lower() if rooms else "", position)
    missing.sort(key=lambda i: (room_rank.get(rooms[i].lower(), n) if rooms and rooms[i] else n, i))
    notes.append("appended steps " + ", ".join(str(i + 1) for i in missing) + " by room order")
    return tuple(order + missing), ParseInfo(status="repaired", detail="; ".join(notes))
