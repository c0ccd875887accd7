"""The parser corpus: messy answers to the paper's ranking prompt, each with its expected
permutation and status; plus room answers and the compact style's JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lgr_ranker import parsing
from lgr_ranker.query import Candidate, Query

DATA = Path(__file__).parent / "data"
CORPUS = json.loads((DATA / "ranking_answers.json").read_text())
CATEGORIES = ("bathroom", "bedroom", "reception room", "laundry room", "kitchen", "home office", "living room", "wall")


def scenario(case: dict) -> tuple[Query, list[str]]:
    rooms = case.get("rooms", CORPUS["rooms"])
    objects = case.get("objects", CORPUS["objects"])
    query = Query(target=CORPUS["target"], room_categories=CATEGORIES, style="paper",
                  candidates=tuple(Candidate(f"v{i}", tuple(o)) for i, o in enumerate(objects)))
    return query, rooms


def test_corpus_is_large_and_covers_every_status() -> None:
    assert len(CORPUS["cases"]) >= 40
    assert {c["status"] for c in CORPUS["cases"]} == {"ok", "repaired", "fallback"}


@pytest.mark.parametrize("case", CORPUS["cases"], ids=[c["name"] for c in CORPUS["cases"]])
def test_ranking_answer(case: dict) -> None:
    query, rooms = scenario(case)
    parsed = parsing.read_ranking(case["answer"], len(query.candidates), rooms, CATEGORIES)
    order, info = parsing.complete(parsed, query, rooms)
    assert [i + 1 for i in order] == case["expected"]
    assert info.status == case["status"], info.detail
    assert sorted(order) == list(range(len(query.candidates)))


def test_repair_and_fallback_say_what_they_did() -> None:
    query, rooms = scenario({})
    _, repaired = parsing.complete(parsing.read_ranking("1. bathroom from Step 3", 8, rooms), query, rooms)
    assert "appended steps 1, 2, 4, 5, 6, 7, 8" in repaired.detail
    _, fallback = parsing.complete(parsing.read_ranking("no idea", 8, rooms), query, rooms)
    assert "no ranking found" in fallback.detail


@pytest.mark.parametrize(("answer", "room"), [
    ("bathroom", "bathroom"),
    ("Bathroom.", "bathroom"),
    ("The most likely room category is **bedroom**, because of the bed and the pillow.", "bedroom"),
    ("Living-room", "living room"),
    ("living_room", "living room"),
    ("Based on the objects, it is most likely a Home Office.", "home office"),
    ('{"room": "kitchen"}', "kitchen"),
    ('```json\n{"room_category": "laundry room"}\n```', "laundry room"),
    ("<think>could be a kitchen?</think>It is a reception room.", "reception room"),
    ("Most likely: bathrooms", "bathroom"),
    ("It looks like a wall with nothing on it.", "wall"),
    ("I cannot tell.", None),
    ("", None),
])
def test_room_answer(answer: str, room: str | None) -> None:
    assert parsing.parse_room(answer, CATEGORIES) == room


def test_room_mentions_prefer_the_longer_category() -> None:
    assert parsing.room_mentions("a living room", ("room", "living room")) == [(2, "living room")]


@pytest.mark.parametrize(("answer", "rooms", "steps"), [
    ('{"rooms": {"1": "kitchen", "2": "bathroom", "3": "bedroom"}, "ranking": [2, 3, 1]}',
     {0: "kitchen", 1: "bathroom", 2: "bedroom"}, [1, 2, 0]),
    ('```json\n{"rooms": ["kitchen", "bathroom", "bedroom"], "ranking": ["Step 2", "Step 1"]}\n```',
     {0: "kitchen", 1: "bathroom", 2: "bedroom"}, [1, 0]),
    ('{"rooms": {"Step 2": "Bathroom", "9": "kitchen", "3": "attic"}, "ranking": [2]}', {1: "bathroom"}, [1]),
    ("1. bathroom from Step 2\n2. kitchen from Step 1", {}, [1, 0]),
])
def test_compact_answer(answer: str, rooms: dict[int, str], steps: list[int]) -> None:
    found, parsed = parsing.read_compact(answer, 3, CATEGORIES)
    assert found == rooms
    assert parsed.steps == steps


PAPER_ANSWER = """Step 1: kitchen
Step 2: bedroom
Step 3: kitchen
Step 4: bathroom
Step 5: bedroom
Step 6: kitchen
Step 7: living-room
Step 8: living-room

living-room

1. living-room from Step 7
2. living-room from Step 8
3. bedroom from Step 2
4. bedroom from Step 5
5. kitchen from Step 1
6. kitchen from Step 3
7. kitchen from Step 6
8. bathroom from Step 4"""
"""The paper's Figures "Output of Step 11", "Output of Step 12" and "Output of Step 13", as one answer."""


def test_the_papers_three_outputs_are_read_apart() -> None:
    split = parsing.split_paper_answer(PAPER_ANSWER, CATEGORIES)
    assert split.listed == {1: "kitchen", 2: "bedroom", 3: "kitchen", 4: "bathroom", 5: "bedroom", 6: "kitchen",
                            7: "living room", 8: "living room"}
    assert split.most_likely == "living room"
    rooms = [split.listed[k] for k in range(1, 9)]
    parsed = parsing.read_paper_ranking(PAPER_ANSWER, 8, rooms, CATEGORIES)
    assert [s + 1 for s in parsed.steps] == [7, 8, 2, 5, 1, 3, 6, 4] and not parsed.inferred
    # With the listing as a bulleted list, a plain reading would take it for the ranking.
    bulleted = PAPER_ANSWER.replace("Step ", "- Step ", 8)
    assert [s + 1 for s in parsing.read_ranking(bulleted, 8, rooms, CATEGORIES).steps] == list(range(1, 9))
    assert [s + 1 for s in parsing.read_paper_ranking(bulleted, 8, rooms, CATEGORIES).steps] == [7, 8, 2, 5, 1, 3, 6, 4]


def test_a_ranking_given_as_step_lines_only_is_still_read() -> None:
    answer = "Step 3: bathroom\nStep 1: bedroom\nStep 2: kitchen"
    parsed = parsing.read_paper_ranking(answer, 3, ["bedroom", "kitchen", "bathroom"], CATEGORIES)
    assert [s + 1 for s in parsed.steps] == [3, 1, 2]
