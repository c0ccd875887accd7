"""The core with the real embedding backend: the paper's two steps, determinism, normalisation,
cache, scores, and how well it classifies rooms."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lgr_common.messages import RankRequest
from lgr_common.metrics import Counters
from lgr_common.store import MemoryStore

from lgr_ranker import Ranker, RankerSettings
from lgr_ranker.backends.embedding import EmbeddingBackend
from lgr_ranker.cache import RankCache
from lgr_ranker.query import normalise

from tests.ranker.ranker_support import DATA, fresh_embedding

VIEWS = [
    {"id": "v0", "objects": ["bed", "pillow", "lamp"]},
    {"id": "v1", "objects": ["refrigerator", "stove"]},
    {"id": "v2", "objects": ["sink", "mirror", "towel"]},
    {"id": "v3", "objects": []},
    {"id": "v4", "objects": ["sofa", "television"]},
    {"id": "v5", "objects": ["washing machine"]},
    {"id": "v6", "objects": ["desk", "laptop"]},
    {"id": "v7", "objects": ["dining table", "chandelier"]},
]


def ranker_for(backend, counters: Counters | None = None) -> Ranker:
    counters = counters or Counters()
    return Ranker(backend, RankCache(MemoryStore(), 3600, counters), counters=counters)


def request(**fields) -> RankRequest:
    return RankRequest.model_validate({"target": "toilet", "candidates": VIEWS, **fields})


async def test_from_settings_builds_the_embedding_backend_by_default() -> None:
    ranker = Ranker.from_settings(RankerSettings(_env_file=None))
    try:
        assert ranker.backend.name == "embedding:all-MiniLM-L6-v2"
        assert not ranker.ready  # nothing is loaded until warm_up or the first rank
    finally:
        await ranker.close()


def hard_rooms(loaded: EmbeddingBackend) -> EmbeddingBackend:
    """The backend before issue 13's change (the view's best room only, room weight 0.7, no
    exploration term), sharing `loaded`'s model: the behaviour the next two tests pin."""
    return EmbeddingBackend(lambda: loaded._ensure_loaded(), loaded.texts, room_weight=0.7, room_softness=0.0,
                            frontier_weight=0.0)


async def test_two_steps_classify_then_rank(embedding_backend) -> None:
    response = await ranker_for(hard_rooms(embedding_backend)).rank(request())
    # The model's own rooms (no room text names an object): most are right; a sofa with a
    # television lands on `wall` and a dining table on `kitchen`, as the model sees them.
    assert response.rooms == {"v0": "bedroom", "v1": "kitchen", "v2": "bathroom", "v3": "wall", "v4": "wall",
                              "v5": "laundry room", "v6": "home office", "v7": "kitchen"}
    assert set(response.rooms.values()) <= set(request().room_categories)
    assert response.ranking[0] == "v2"
    # v3 saw nothing: classified `wall` (step 1), but that is no evidence of a wall, so it ranks
    # as an unknown room, after the bathroom and before every view that shows another room.
    assert response.ranking[1] == "v3"
    assert sorted(response.ranking) == sorted(v["id"] for v in VIEWS)
    assert response.parse.status == "ok"
    assert response.llm_calls == 9  # 8 classifications + 1 ranking, as the paper's flow
    assert response.scores == {cid: 1 / r for r, cid in enumerate(response.ranking, start=1)}
    assert response.backend == "embedding:all-MiniLM-L6-v2"


async def test_an_empty_view_ranks_as_an_unknown_room(embedding_backend) -> None:
    """No detection = unknown room, scored by the soft maximum of the target's room affinities:
    above views that show other rooms, below one that shows the target's room; a view whose
    objects put it on `wall` (blocked) still ranks last."""
    views = [{"id": "bed", "objects": ["bed", "pillow"]}, {"id": "empty", "objects": []},
             {"id": "kitchen", "objects": ["refrigerator", "stove"]},
             {"id": "bath", "objects": ["sink", "towel", "bathtub"]}]
    ranker = ranker_for(hard_rooms(embedding_backend))
    toilet = await ranker.rank(RankRequest.model_validate({"target": "toilet", "candidates": views}))
    assert toilet.ranking[:2] == ["bath", "empty"] and toilet.rooms["empty"] == "wall"
    bed = await ranker.rank(RankRequest.model_validate({"target": "bed", "candidates": views}))
    assert bed.ranking[:2] == ["bed", "empty"]
    blocked = views + [{"id": "blank", "objects": ["blank wall"]}]
    ranked = await ranker.rank(RankRequest.model_validate({"target": "toilet", "candidates": blocked}))
    assert ranked.rooms["blank"] == "wall" and ranked.ranking[-1] == "blank"
    # The room term of an empty view lies between the mean and the maximum of the affinities,
    # and tends to the maximum as the temperature falls.
    target_room = np.array([0.7, 0.3, 0.35])
    rooms = ("bathroom", "bedroom", "kitchen")
    soft = embedding_backend.unknown_room_affinity(target_room, rooms)
    assert target_room.mean() < soft < target_room.max()
    cold = EmbeddingBackend(embedding_backend._load, embedding_backend.texts, room_temperature=0.001)
    assert cold.unknown_room_affinity(target_room, rooms) == pytest.approx(0.7, abs=0.01)
    assert cold.fingerprint != embedding_backend.fingerprint  # the cache key changes with it


async def test_default_room_term_is_soft_and_frontier_cells_add_an_exploration_term(embedding_backend) -> None:
    """The defaults chosen on the tuning set with `lgr eval-ranker` (navigator README): a view's
    room term is the target's affinity expected over P(room | view), and a candidate's
    `frontier_cells` (the robot's map) add min(1, cells / 200) x frontier_weight."""
    backend = embedding_backend
    assert backend.room_softness > 0 and backend.frontier_weight > 0
    target_room = np.array([0.7, 0.3, 0.35, 0.9])
    categories = ("bathroom", "bedroom", "kitchen", "wall")
    votes = np.array([0.5, 0.45, 0.1, 0.9])  # `wall` is left out of the expectation
    soft = backend.room_affinity(votes, target_room, categories)
    assert 0.3 < soft < 0.7
    hard = hard_rooms(backend)
    assert hard.room_affinity(votes, target_room, categories) == 0.9  # the best room, `wall` included
    views = [{"id": "a", "objects": []}, {"id": "b", "objects": [], "frontier_cells": 300},
             {"id": "c", "objects": [], "frontier_cells": 50}]
    ranker = ranker_for(backend)
    response = await ranker.rank(RankRequest.model_validate({"target": "toilet", "candidates": views}))
    assert response.ranking == ["b", "c", "a"]
    assert (await ranker_for(hard).rank(RankRequest.model_validate(
        {"target": "toilet", "candidates": views}))).ranking == ["a", "b", "c"]  # weight 0: ties, in order
    plain = normalise(RankRequest.model_validate({"target": "toilet", "candidates": views[:1]}), "paper")
    with_cells = normalise(RankRequest.model_validate({"target": "toilet", "candidates": [
        {"id": "a", "objects": [], "frontier_cells": 3}]}), "paper")
    assert ranker.key(plain) != ranker.key(with_cells)  # what the map says is part of the cache key


async def test_the_target_in_view_ranks_first(embedding_backend) -> None:
    views = [{"id": "a", "objects": ["bed", "pillow"]}, {"id": "b", "objects": ["bed", "laptop", "desk"]},
             {"id": "c", "objects": ["sofa"]}]
    response = await ranker_for(embedding_backend).rank(RankRequest.model_validate(
        {"target": "laptop", "candidates": views}))
    assert response.ranking[0] == "b"
    # The knowledge is softmax(knowledge score / T) over the candidates: the same order here.
    assert sorted(response.knowledge, key=response.knowledge.get, reverse=True) == response.ranking
    assert sum(response.knowledge.values()) == pytest.approx(1.0, abs=1e-5)
    assert response.knowledge["b"] > 0.5  # a view that shows the target is far more likely


async def test_same_answer_regardless_of_cache_and_of_what_was_encoded_before(embedding_backend) -> None:
    warm = ranker_for(embedding_backend)
    for target in ("bed", "sofa", "oven"):  # other texts encoded first, in another order
        await warm.rank(request(target=target))
    first = await warm.rank(request())
    again = await warm.rank(request())
    cold = await ranker_for(fresh_embedding(embedding_backend)).rank(request())
    assert again.cached and not first.cached and not cold.cached
    for other in (again, cold):
        assert (other.ranking, other.rooms, other.scores, other.parse) == (first.ranking, first.rooms, first.scores,
                                                                           first.parse)


async def test_spelling_variants_share_one_cached_answer(embedding_backend) -> None:
    ranker = ranker_for(embedding_backend)
    plain = await ranker.rank(RankRequest.model_validate({"target": "dining table", "candidates": [
        {"id": "a", "objects": ["dining table", "chair"]}, {"id": "b", "objects": ["bed"]}]}))
    variant = await ranker.rank(RankRequest.model_validate({"target": " Dining_Table ", "request_id": "r-1",
                                                            "candidates": [
        {"id": "a", "objects": ["Chair", "DiningTable", "chair"]}, {"id": "b", "objects": ["bed"]}]}))
    assert variant.cached and variant.ranking == plain.ranking and variant.request_id == "r-1"
    assert variant.llm_calls == 0  # no model was asked this time


async def test_rrf_k_changes_scores_not_the_cache_key(embedding_backend) -> None:
    counters = Counters()
    ranker = ranker_for(embedding_backend, counters)
    paper = await ranker.rank(request())
    smoothed = await ranker.rank(request(rrf_k=60))
    assert smoothed.cached and smoothed.ranking == paper.ranking
    assert smoothed.scores[smoothed.ranking[0]] == pytest.approx(1 / 61)
    assert counters.get("cache_hits") == 1 and counters.get("cache_misses") == 1


async def test_prompt_style_is_part_of_the_key_and_compact_is_one_call(embedding_backend) -> None:
    ranker = ranker_for(embedding_backend)
    paper = await ranker.rank(request())
    compact = await ranker.rank(request(prompt_style="compact"))
    assert not compact.cached and compact.llm_calls == 1 and compact.ranking == paper.ranking


async def test_identical_views_are_classified_once(embedding_backend) -> None:
    views = [{"id": "a", "objects": ["bed"]}, {"id": "b", "objects": ["bed"]}, {"id": "c", "objects": ["sink"]}]
    response = await ranker_for(embedding_backend).rank(RankRequest.model_validate(
        {"target": "toilet", "candidates": views}))
    assert response.llm_calls == 3  # {bed}, {sink}, and the ranking
    assert response.ranking[0] == "c" and response.ranking[1:] == ["a", "b"]  # a tie keeps request order


async def test_user_room_categories(embedding_backend) -> None:
    response = await ranker_for(embedding_backend).rank(RankRequest.model_validate({
        "target": "car", "room_categories": ["garage", "bedroom"],
        "candidates": [{"id": "a", "objects": ["bed"]}, {"id": "b", "objects": ["bicycle", "toolbox"]}]}))
    assert response.rooms == {"a": "bedroom", "b": "garage"}
    assert response.ranking == ["b", "a"]


async def test_a_single_candidate_needs_no_ranking_call(embedding_backend) -> None:
    response = await ranker_for(embedding_backend).rank(RankRequest.model_validate(
        {"target": "toilet", "candidates": [{"id": "only", "objects": ["sink"]}]}))
    assert response.ranking == ["only"] and response.llm_calls == 1 and response.scores == {"only": 1.0}


def test_room_accuracy_and_hit_rate_on_the_house_views(embedding_backend) -> None:
    """The views of the bundled houses with their true rooms (tests/ranker/data/house_views.json,
    from the simulator's ground truth): the model-only texts classify better than always naming
    the most frequent room, and rank a view into a room holding the target first more often than
    a random order would (measured: 45.5 % vs 38.0 %, 70.2 % vs 49.7 %; README, "Measured")."""
    data = json.loads((DATA / "house_views.json").read_text())
    rooms = tuple(data["room_categories"])
    matrix = embedding_backend.room_matrix(rooms)
    truth, correct = [], 0
    hits = trials = 0
    expected = 0.0
    for viewpoint in data["viewpoints"]:
        views = viewpoint["views"]
        query = normalise(RankRequest.model_validate({"target": "x", "room_categories": list(rooms), "candidates": [
            {"id": str(k), "objects": v["objects"]} for k, v in enumerate(views)]}), "paper")
        for view, candidate in zip(views, query.candidates):
            if view["room_from"] == "objects":
                truth.append(view["room"])
                correct += rooms[int(embedding_backend.room_scores(candidate.objects, matrix).argmax())] == view["room"]
        for target, good in viewpoint["target_rooms"].items():
            right = [v["room"] in good for v in views]
            if any(right) and not all(right):
                order = embedding_backend.rank_sync(normalise(RankRequest.model_validate(
                    {"target": target, "room_categories": list(rooms),
                     "candidates": [{"id": str(k), "objects": v["objects"]} for k, v in enumerate(views)]}), "paper"))
                hits += right[order.order[0]]
                trials += 1
                expected += sum(right) / len(right)
    majority = max(truth.count(r) for r in set(truth)) / len(truth)
    assert len(truth) > 500 and trials > 200
    assert correct / len(truth) > majority + 0.05
    assert hits / trials > expected / trials + 0.15


async def test_redis_cache_has_a_ttl_and_survives_a_new_ranker(ranker_redis, embedding_backend) -> None:
    import redis.asyncio as aioredis

    from lgr_common.store import RedisStore, redis_client

    def ranker() -> Ranker:
        counters = Counters()
        return Ranker(embedding_backend, RankCache(RedisStore(redis_client(ranker_redis), "lgr:ranker"), 120, counters),
                      counters=counters)

    first = await ranker().rank(request())
    second = await ranker().rank(request())  # another process would see the same cache
    assert not first.cached and second.cached and second.ranking == first.ranking
    client = aioredis.Redis.from_url(ranker_redis)
    keys = await client.keys("lgr:ranker:rank:v1:*")
    assert len(keys) == 1 and 0 < await client.pttl(keys[0]) <= 120_000
    await client.aclose()
