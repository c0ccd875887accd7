"""The score map: reciprocal-rank fusion cell by cell, aggregation, decay, and reading rankings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgr_common.geometry import GridFrame
from lgr_common.messages import RankCandidate, RankRequest, RankResponse

from lgr_common.messages import reciprocal_scores
from lgr_mapper.score_map import ScoreMap, ranking_order

FRAME = GridFrame(-6.0, -6.0, 0.1, 120, 120)
HEADINGS = [45.0 * i for i in range(8)]


def _cell(x: float, z: float) -> tuple[int, int]:
    return FRAME.to_cell(x, z)


def _at(bearing_deg: float, distance: float, origin=(0.0, 0.0)) -> tuple[float, float]:
    b = math.radians(bearing_deg)
    return origin[0] + distance * math.sin(b), origin[1] + distance * math.cos(b)


@pytest.mark.parametrize("k", [0.0, 60.0])
def test_two_rankings_add_up_cell_by_cell_as_the_formula_says(k):
    score_map = ScoreMap(np.zeros((120, 120), np.float32))
    first = [6, 7, 0, 1, 2, 3, 4, 5]  # view 6 best, view 5 worst
    second = [2, 1, 0, 3, 4, 5, 6, 7]
    a, b = (0.0, 0.0), (2.0, 0.0)
    score_map.add_viewpoint(FRAME, a, HEADINGS, reciprocal_scores(first, k), 45.0, 5.0)
    score_map.add_viewpoint(FRAME, b, HEADINGS, reciprocal_scores(second, k), 45.0, 5.0)

    def expected(x: float, z: float) -> float:
        total = 0.0
        for origin, order in ((a, first), (b, second)):
            dx, dz = x - origin[0], z - origin[1]
            if math.hypot(dx, dz) <= 5.0:
                bearing = math.degrees(math.atan2(dx, dz)) % 360.0
                view = round(bearing / 45.0) % 8
                total += 1.0 / (k + order.index(view) + 1)
        return total

    rng = np.random.default_rng(7)
    points = rng.uniform(-5.5, 5.5, size=(400, 2))
    checked = 0
    for x, z in points:
        row, col = _cell(x, z)
        cx, cz = FRAME.to_world(row, col)
        # Sector borders and range edges are tested apart; here the cell centre decides.
        if any(abs((math.degrees(math.atan2(cx - o[0], cz - o[1])) - 22.5) % 45.0) < 1.0 for o in (a, b)):
            continue
        if any(abs(math.hypot(cx - o[0], cz - o[1]) - 5.0) < 0.2 for o in (a, b)):
            continue
        assert score_map.values[row, col] == pytest.approx(expected(cx, cz), rel=1e-6), (cx, cz)
        checked += 1
    assert checked > 250
    # Spot values: 1 m ahead of `a` is its view 0 (rank 3) and `b`'s view 7 (rank 8); 4 m west
    # of `a` is its view 6 (rank 1) and out of `b`'s range.
    assert score_map.values[_cell(*_at(0.0, 1.0))] == pytest.approx(1 / (k + 3) + 1 / (k + 8))
    assert score_map.values[_cell(*_at(270.0, 4.0))] == pytest.approx(1 / (k + 1))


def test_every_cell_in_range_gets_exactly_one_views_score():
    score_map = ScoreMap(np.zeros((120, 120), np.float32))
    score_map.add_viewpoint(FRAME, (0.0, 0.0), HEADINGS, [1.0] * 8, 45.0, 5.0)
    rows, cols = np.mgrid[0:120, 0:120]
    x, z = FRAME.to_world(rows, cols)
    inside = np.hypot(x, z) <= 4.9
    assert (score_map.values[inside] == 1.0).all()
    assert (score_map.values[np.hypot(x, z) > 5.2] == 0.0).all()


def test_aggregation_and_decay():
    score_map = ScoreMap(np.array([[1.0, 2.0], [3.0, 6.0]], np.float32))
    cells = np.array([[0, 0], [1, 1], [0, 1]])
    assert score_map.aggregate(cells, "max") == 6.0
    assert score_map.aggregate(cells, "mean") == 3.0
    assert score_map.aggregate(cells, "sum") == 9.0
    assert score_map.aggregate(np.zeros((0, 2), int), "mean") == 0.0
    score_map.decay(0.5)
    assert score_map.values.tolist() == [[0.5, 1.0], [1.5, 3.0]]


def _request(ids: list[str]) -> RankRequest:
    return RankRequest(target="toilet", candidates=[RankCandidate(id=i) for i in ids])


def _response(ranking: list[str]) -> RankResponse:
    return RankResponse(ranking=ranking, scores={}, rooms={}, backend="t", parse={"status": "ok"})


def test_reading_a_ranking_repairs_what_it_can():
    request = _request(["v0", "v1", "v2", "v3"])
    assert ranking_order(request, _response(["v2", "v0", "v3", "v1"])) == [2, 0, 3, 1]
    # Unknown and repeated ids are dropped; left-out candidates follow in request order.
    assert ranking_order(request, _response(["v3", "x9", "v3", "v1"])) == [3, 1, 0, 2]
    assert ranking_order(request, _response(["nope"])) is None
    assert reciprocal_scores([2, 0, 3, 1], 0.0) == [0.5, 0.25, 1.0, 1 / 3]
    assert reciprocal_scores([2, 0, 3, 1], 60.0) == [1 / 62, 1 / 64, 1 / 61, 1 / 63]


def test_mean_fusion_averages_the_rankings_each_cell_received():
    """Two viewpoints: where both sectors cover a cell it holds the mean of their reciprocal
    ranks, where one does its score; `sum` holds their sum. Counts stay in `weights`."""
    first = [6, 7, 0, 1, 2, 3, 4, 5]
    second = [2, 1, 0, 3, 4, 5, 6, 7]
    a, b = (0.0, 0.0), (2.0, 0.0)
    maps = {}
    for fusion in ("sum", "mean"):
        score_map = ScoreMap(np.zeros((120, 120), np.float32), fusion=fusion)
        score_map.add_viewpoint(FRAME, a, HEADINGS, reciprocal_scores(first, 0.0), 45.0, 5.0)
        score_map.add_viewpoint(FRAME, b, HEADINGS, reciprocal_scores(second, 0.0), 45.0, 5.0)
        maps[fusion] = score_map
    both = _cell(*_at(0.0, 1.0))  # a's view 0 (rank 3), b's view 7 (rank 8)
    one = _cell(*_at(270.0, 4.0))  # a's view 6 (rank 1) only
    assert maps["sum"].fused()[both] == pytest.approx(1 / 3 + 1 / 8)
    assert maps["mean"].fused()[both] == pytest.approx((1 / 3 + 1 / 8) / 2)
    assert maps["mean"].fused()[one] == pytest.approx(1.0)
    assert maps["mean"].weights[both] == 2 and maps["mean"].weights[one] == 1
    far = _cell(5.9, -5.9)
    assert maps["mean"].fused()[far] == 0.0 and maps["mean"].weights[far] == 0  # never ranked: 0, not NaN
    # A frontier's aggregate reads the fused map; rankings_at says how many rankings it rests on.
    cells = np.array([both, one])
    assert maps["mean"].aggregate(cells, "mean") == pytest.approx(((1 / 3 + 1 / 8) / 2 + 1.0) / 2)
    assert maps["mean"].rankings_at(cells) == pytest.approx(1.5)
    assert maps["sum"].aggregate(cells, "max") == pytest.approx(1.0)


def test_mean_fusion_does_not_grow_with_how_often_a_place_was_seen():
    """The defect of the plain sum: a place ranked third from ten viewpoints outscores one
    ranked first once. The mean keeps the first-ranked place ahead."""
    north, south = _cell(0.0, 2.5), _cell(0.0, -2.5)
    often = reciprocal_scores([1, 2, 4, 3, 5, 6, 7, 0], 0.0)  # from (0, 5.5): view 4 (south) third
    once = reciprocal_scores([0, 1, 2, 3, 4, 5, 6, 7], 0.0)   # from (0, -5.5): view 0 (north) first
    for fusion, north_wins in (("sum", True), ("mean", False)):
        score_map = ScoreMap(np.zeros((120, 120), np.float32), fusion=fusion)
        for _ in range(10):
            score_map.add_viewpoint(FRAME, (0.0, 5.5), HEADINGS, often, 45.0, 5.0)
        score_map.add_viewpoint(FRAME, (0.0, -5.5), HEADINGS, once, 45.0, 5.0)
        values = score_map.fused()
        assert values[north] == pytest.approx(10 / 3 if fusion == "sum" else 1 / 3)
        assert values[south] == pytest.approx(1.0)
        assert (values[north] > values[south]) == north_wins, fusion


def test_decay_applies_to_sums_and_counts_alike():
    score_map = ScoreMap(np.array([[1.0, 2.0]], np.float32), np.array([[1.0, 4.0]], np.float32), fusion="mean")
    score_map.decay(0.5)
    assert score_map.values.tolist() == [[0.5, 1.0]] and score_map.weights.tolist() == [[0.5, 2.0]]
    assert score_map.fused().tolist() == [[1.0, 0.5]]  # the mean is unchanged by decay alone
