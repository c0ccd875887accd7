"""`lgr eval-ranker`: the offline measure of ranking quality (issue 13)."""

from __future__ import annotations

import asyncio
import json
import zlib

import numpy as np
import pytest

from lgr_common.messages.ranking import RankCandidate, RankRequest

from lgr_eval.commands.eval_ranker import split_variants
from lgr_eval.studies import ranking_quality as rq
from lgr_eval.episodes.sets import HOUSES_DIR


def _encode(text: str) -> np.ndarray:  # a fixed random vector per text: no model needed
    return np.random.default_rng(zlib.crc32(text.encode())).normal(size=16)


def _record(objects: list[list[str]], oracle: list[int], free: list[float] | None = None) -> dict:
    free = free or [3.0] * len(objects)
    return {
        "episode": "e0", "viewpoint": 0, "xz": [0.0, 0.0], "target": "toilet",
        "room_categories": ["bathroom", "bedroom", "kitchen", "living room", "wall"],
        "views": [{"index": i, "heading": 45.0 * i, "objects": o, "free_mean": free[i], "free_open": 0.0,
                   "frontiers": [], "detections": [{"label": x, "score": 0.9, "range": 2.0} for x in o]}
                  for i, o in enumerate(objects)],
        "objects": [], "ranking": [f"v{i}" for i in range(len(objects))], "oracle": [f"v{i}" for i in oracle], "oracle_distance": {},
    }


def test_the_knobless_variant_is_the_shipped_backend_and_metrics_hit_their_bounds():
    from lgr_ranker.backends.embedding import EmbeddingBackend, RoomTexts
    from lgr_ranker.query import normalise

    backend = EmbeddingBackend(lambda: _encode, RoomTexts.load())
    views = [["sofa", "tv"], [], ["bed"], ["sink", "towel"], ["refrigerator"], [], ["toilet"], ["chair"]]
    record = _record(views, oracle=[6, 3, 0, 1, 2, 4, 5, 7])
    query = normalise(RankRequest(target="toilet", room_categories=record["room_categories"], candidates=[
        RankCandidate(id=f"v{i}", objects=o, heading_deg=45.0 * i) for i, o in enumerate(views)]), "paper")
    shipped = list(backend.rank_sync(query).order)
    scorer = rq.EmbeddingScorer(backend)
    assert rq.order_of(scorer.scores(record, rq.Knobs())) == shipped
    # A depth-blocked view ranks after every open one.
    record_walls = _record(views, oracle=list(range(8)), free=[3.0] * 6 + [0.4, 3.0])
    plain, walls = scorer.scores(record_walls, rq.Knobs()), scorer.scores(record_walls, rq.Knobs(wall=1.0))
    assert walls[6] < min(s for i, s in enumerate(plain) if i != 6 and s > -50) and plain[6] > -50

    ranks = rq.oracle_ranks(record)
    assert rq.metrics([6, 3, 0, 1, 2, 4, 5, 7], ranks) == {"top1": 1.0, "rank": 1.0, "rho": 1.0, "ndcg": 1.0}
    worst = rq.metrics([7, 5, 4, 2, 1, 0, 3, 6], ranks)
    assert worst["rank"] == 8.0 and worst["rho"] == pytest.approx(-1.0) and worst["ndcg"] < 1.0

    rows = rq.score([record], ["shipped", "shuffled", "embedding", "embedding:w=0.3,range=1"],
                    scorer_factory=lambda: scorer, boot=50)
    by = {r["variant"]: r for r in rows}
    assert by["shuffled"]["rank"] != by["embedding"]["rank"] or by["shuffled"]["top1"] < 1.0
    assert by["embedding:w=0.3,range=1"]["rank"] == ranks[0]  # all beyond 1 m: all empty, ties in view order
    with pytest.raises(ValueError, match="bad knob"):
        rq.Knobs.parse("colour=3")
    assert list(split_variants("shipped,embedding:w=0.3,range=2,shuffled")) == ["shipped", "embedding:w=0.3,range=2",
                                                                          "shuffled"]


def test_the_frontier_ablation_ranks_by_the_maps_frontier_cells_only():
    from lgr_eval.bounds import rankers as bounds

    request = RankRequest(target="toilet", candidates=[
        RankCandidate(id="v0", objects=["toilet"], frontier_cells=0), RankCandidate(id="v1", frontier_cells=40),
        RankCandidate(id="v2"), RankCandidate(id="v3", frontier_cells=300), RankCandidate(id="v4", frontier_cells=40)])
    assert bounds.frontier_order(request) == [3, 1, 4, 0, 2]


def test_recording_logs_each_view_request_with_the_oracles_order(tmp_path, monkeypatch):
    """One real in-process episode, two viewpoints, on the shuffled ranker (no model to load)."""
    monkeypatch.setenv("LGR_SIM_RENDERER", "tiny")
    monkeypatch.setenv("LGR_SIM_MESHES", "false")
    out = tmp_path / "log.jsonl"
    count = asyncio.run(rq.record([HOUSES_DIR / "procthor_4room_mq1.json"], 1, 3, "random@shuffled", out,
                                  max_viewpoints=2))
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert count == len(lines) == 2
    for line in lines:
        ids = [f"v{v['index']}" for v in line["views"]]
        assert sorted(line["oracle"]) == sorted(ids) == sorted(line["ranking"]) and line["ranked_by"] == "shuffled"
        distances = {k: v for k, v in line["oracle_distance"].items() if v is not None}
        if distances:  # the oracle's first view holds the nearest instance
            assert line["oracle"][0] == min(distances, key=distances.get)
        for view in line["views"]:
            assert 0.0 <= view["free_open"] <= 1.0 and view["free_mean"] >= 0.0
            assert set(view["objects"]) <= {d["label"] for d in view["detections"]}
    rows = rq.score(lines, ["shipped", "shuffled"], boot=20)
    assert [r["requests"] for r in rows] == [2, 2]


def test_the_controls_swap_the_target_and_keep_only_the_requests_that_steer():
    from lgr_ranker.backends.embedding import EmbeddingBackend, RoomTexts

    scorer = rq.EmbeddingScorer(EmbeddingBackend(lambda: _encode, RoomTexts.load()))
    views = [["sofa"], ["bed"], ["sink", "towel"], ["toilet"]]
    seen = _record(views, oracle=[3, 2, 1, 0])
    unseen = {**_record([["sofa"], ["chair"], ["sink"], []], oracle=[2, 1, 0, 3]), "episode": "e1", "target": "bed"}
    unseen["objects"] = [{"label": "chair", "xz": [1.0, 1.0], "count": 1}]
    on_map = {**_record([["sofa"], [], [], []], oracle=[0, 1, 2, 3]), "episode": "e2"}
    on_map["objects"] = [{"label": "Toilet", "xz": [2.0, 0.0], "count": 1}]
    assert [rq.target_known(r) for r in (seen, unseen, on_map)] == [True, False, True]

    rows = rq.score([seen, unseen, on_map], ["embedding", "embedding:target=other"], scorer_factory=lambda: scorer,
                    boot=20, requests="unseen")
    assert [r["requests"] for r in rows] == [1, 1]
    # The control ranks for the next other target of the logs: bed -> toilet, toilet -> bed (wraps round).
    assert scorer.targets == ["bed", "toilet"]
    assert scorer.target_of(unseen, rq.Knobs(target="other")) == "toilet"
    assert scorer.target_of(seen, rq.Knobs(target="other")) == "bed"
    assert scorer.scores(seen, rq.Knobs(target="other")) == scorer.scores({**seen, "target": "bed"}, rq.Knobs())
    assert scorer.scores(seen, rq.Knobs(target="other")) != scorer.scores(seen, rq.Knobs())
    with pytest.raises(ValueError, match="own or other"):
        scorer.target_of(seen, rq.Knobs.parse("target=mine"))
