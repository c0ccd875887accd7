"""The core end to end: what it asks the ranker, how it fuses the answers, degraded mode,
determinism and the snapshot round trip."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from lgr_common import wire
from lgr_common.errors import ContractError, EpisodeError
from lgr_common.messages import FrontierFeedback, MapState, RankRequest, RankResponse, reciprocal_rank
from mapper_scenes import Box, detections_message, room, views_message

from lgr_mapper import snapshot
from lgr_mapper.config import MapperConfig
from lgr_mapper.core import MapperCore, process_viewpoint

SCENE = room(6.0, 4.0, door=(2.5, 3.5)) + [Box(1.0, 1.6, 0.0, 0.45, 1.0, 1.6)]
TOILET = (3.0, 0.4, 5.5)


def _answer(request: RankRequest, ranking: list[str] | None = None) -> RankResponse:
    ranking = ranking or [c.id for c in request.candidates][::-1]
    return RankResponse(ranking=ranking, scores={i: reciprocal_rank(r, request.rrf_k) for r, i in enumerate(ranking, 1)},
                        rooms={c.id: "bathroom" for c in request.candidates}, backend="test",
                        parse={"status": "ok"}, llm_calls=2)


async def reverse_rank(request: RankRequest) -> RankResponse:
    return _answer(request)


async def broken_rank(request: RankRequest) -> RankResponse:
    raise ConnectionError("ranker down")


@functools.lru_cache(maxsize=None)  # rendering is the slow part of these tests
def _viewpoint(vp: int, x: float, z: float, episode: str = "e1"):
    views = views_message(SCENE, x, z, episode_id=episode, viewpoint=vp)
    detections = detections_message(views, {0: [("toilet", TOILET), ("sink", (3.4, 0.8, 5.2))], 3: [("bed", (5.0, 0.3, 0.5))]})
    return views, detections


async def test_a_viewpoint_asks_for_its_8_views_with_their_objects_and_fuses_the_ranking():
    core = MapperCore(MapperConfig(list_query_max_frontiers=0), "robot0", "e1", target="toilet")
    views, detections = _viewpoint(0, 3.0, 2.0)
    requests = core.integrate(views, detections)
    assert len(requests) == 1
    (request,) = requests
    assert request.target == "toilet" and [c.id for c in request.candidates] == [f"v{i}" for i in range(8)]
    assert request.candidates[0].objects == ["toilet", "sink"] and request.candidates[3].objects == ["bed"]
    assert [c.heading_deg for c in request.candidates] == [45.0 * i for i in range(8)]
    core.fuse(request, _answer(request))
    state = core.state()
    assert state.ranker_calls == 1 and state.ranker_failures == 0
    assert state.ranking.ranking == [7, 6, 5, 4, 3, 2, 1, 0] and state.ranking.status == "ok"
    assert state.ranking.scores == [1 / (8 - i) for i in range(8)]
    assert state.ranking.rooms == ["bathroom"] * 8
    # View 7 (315°) ranked best: 1 m along it the score map holds 1/(0 + 1).
    score_map = state.score_map.to_numpy()
    frame = core.occupancy.frame
    x, z = 3.0 - 0.7071, 2.0 + 0.7071
    assert score_map[frame.to_cell(x, z)] == pytest.approx(1.0)
    labels = sorted(o.label for o in state.objects)
    assert labels == ["bed", "sink", "toilet"]


async def test_a_ranker_outage_scores_neutrally_is_counted_and_the_episode_goes_on():
    core = MapperCore(MapperConfig(), "robot0", "e1", target="toilet")
    state = await process_viewpoint(core, *_viewpoint(0, 3.0, 2.0), broken_rank)
    assert state.ranker_failures == state.ranker_calls >= 1
    assert state.ranking.status == "neutral" and state.ranking.scores == [0.0] * 8
    assert not state.score_map.to_numpy().any()
    assert all(f.score == 0.0 for f in state.frontiers)
    assert state.frontiers  # the map itself is built: distance alone decides
    state = await process_viewpoint(core, *_viewpoint(1, 2.0, 3.0), reverse_rank)
    assert state.viewpoint == 1 and state.ranking.status == "ok"
    assert state.ranker_failures < state.ranker_calls
    assert state.score_map.to_numpy().max() > 0


async def test_a_short_frontier_list_is_ranked_in_one_query_and_fused_into_its_frontiers():
    core = MapperCore(MapperConfig(list_query_max_frontiers=8), "robot0", "e1", target="toilet")
    views, detections = _viewpoint(0, 3.0, 2.0)
    requests = core.integrate(views, detections)
    assert len(requests) == 2
    frontier_request = requests[1]
    ids = [f.id for f in core.frontiers]
    assert [c.id for c in frontier_request.candidates] == [f"f{i}" for i in ids] and len(ids) >= 2
    # The doorway's frontier is described by the toilet and the sink seen beyond it.
    door = min(core.frontiers, key=lambda f: abs(f.centroid_xz[1] - 5.0))
    described = next(c for c in frontier_request.candidates if c.id == f"f{door.id}")
    assert described.objects[:2] == ["toilet", "sink"]
    before = {f.id: f.score for f in core.state().frontiers}
    best_first = [f"f{door.id}"] + [f"f{i}" for i in ids if i != door.id]
    core.fuse(requests[0], None)  # the views' ranking failed: only the list query counts here
    core.fuse(frontier_request, _answer(frontier_request, best_first))
    after = {f.id: f.score for f in core.state().frontiers}
    for rank, candidate in enumerate(best_first, start=1):
        frontier_id = int(candidate[1:])
        assert after[frontier_id] == pytest.approx(before[frontier_id] + 1.0 / rank)
    assert core.state().ranker_calls == 2 and core.state().ranker_failures == 1


async def test_the_same_messages_give_the_same_map_bit_for_bit():
    states = []
    for _ in range(2):
        core = MapperCore(MapperConfig(), "robot0", "e1", target="toilet")
        for vp, (x, z) in enumerate([(3.0, 2.0), (1.0, 3.2), (3.0, 4.5)]):
            state = await process_viewpoint(core, *_viewpoint(vp, x, z), reverse_rank)
        states.append(wire.encode(state))
    assert states[0] == states[1]
    state = wire.decode(MapState, states[0])
    assert state.viewpoint == 2 and state.grid_info.rows == state.grid.to_numpy().shape[0]


async def test_a_snapshot_restores_the_core_exactly_and_it_continues_identically():
    core = MapperCore(MapperConfig(), "robot0", "e1", target="toilet")
    await process_viewpoint(core, *_viewpoint(0, 3.0, 2.0), reverse_rank)
    core.feedback(FrontierFeedback(episode_id="e1", unreachable=[core.frontiers.ids()[0]]))
    restored = snapshot.load(snapshot.dump(core))
    assert wire.encode(restored.state()) == wire.encode(core.state())
    for c in (core, restored):
        await process_viewpoint(c, *_viewpoint(1, 1.0, 3.2), reverse_rank)
    assert wire.encode(restored.state()) == wire.encode(core.state())
    assert np.array_equal(restored.occupancy.logodds, core.occupancy.logodds)


async def test_without_a_target_the_map_is_built_but_nothing_is_ranked():
    core = MapperCore(MapperConfig(), "robot0", "e1")
    calls = []

    async def rank(request):
        calls.append(request)
        return _answer(request)

    state = await process_viewpoint(core, *_viewpoint(0, 3.0, 2.0), rank)
    assert calls == [] and state.ranker_calls == 0 and state.frontiers
    core.feedback(FrontierFeedback(episode_id="e1", target="toilet"))
    await process_viewpoint(core, *_viewpoint(1, 1.0, 3.2), rank)
    assert calls and calls[0].target == "toilet"


def test_messages_of_another_episode_or_viewpoint_are_rejected():
    core = MapperCore(MapperConfig(), "robot0", "e1", target="toilet")
    views, detections = _viewpoint(0, 3.0, 2.0)
    with pytest.raises(ContractError, match="sent to the map of"):
        core.integrate(views_message(SCENE, 3.0, 2.0, episode_id="other"), None)
    with pytest.raises(ContractError, match="do not belong"):
        core.integrate(views, detections.model_copy(update={"viewpoint": 4}))
    with pytest.raises(EpisodeError):
        core.feedback(FrontierFeedback(episode_id="other"))
    requests = core.integrate(views, detections)
    core.fuse(requests[0], None)
    with pytest.raises(ContractError, match="not asked"):
        core.fuse(requests[0], None)  # fused twice


async def test_fusions_combine_view_sectors_and_list_queries_as_documented():
    """`sum` adds the list query's reciprocal rank to the map's; `mean` averages every rank a
    frontier received (its cells' rankings and the list query's), so it stays within [1/8, 1]."""
    scores = {}
    for fusion in ("sum", "mean"):
        core = MapperCore(MapperConfig(list_query_max_frontiers=8, score_fusion=fusion), "robot0", "e1",
                          target="toilet")
        for vp, (x, z) in enumerate([(3.0, 2.0), (1.0, 3.2)]):
            views, detections = _viewpoint(vp, x, z)
            requests = core.integrate(views, detections)
            assert len(requests) == 2
            core.fuse(requests[0], _answer(requests[0]))
            listed = [c.id for c in requests[1].candidates]
            core.fuse(requests[1], _answer(requests[1], listed))  # list order: f{first} ranked 1
        first = core.frontiers.frontiers[0]
        mapped = core.score_map.aggregate(first.cells, "mean")
        rankings = core.score_map.rankings_at(first.cells)
        scores[fusion] = {f.id: f.score for f in core.state().frontiers}
        if fusion == "sum":
            assert scores[fusion][first.id] == pytest.approx(mapped + first.list_score)
        else:
            assert rankings > 0 and first.list_count >= 1
            assert scores[fusion][first.id] == pytest.approx(
                (mapped * rankings + first.list_score) / (rankings + first.list_count))
            assert all(1 / 8 - 1e-6 <= s <= 1 + 1e-6 for s in scores[fusion].values())
            assert core.state().score_map.to_numpy().max() <= 1 + 1e-6
    assert max(scores["sum"].values()) > 1.0  # the plain sum outgrows a single ranking's scale


def test_each_view_carries_the_frontier_cells_in_its_sector():
    """What the ranker's exploration term reads: the cells of the frontiers whose representative
    lies in the view's sector, from the robot's own map."""
    core = MapperCore(MapperConfig(list_query_max_frontiers=0), "robot0", "e1", target="toilet")
    views, detections = _viewpoint(0, 3.0, 2.0)
    (request,) = core.integrate(views, detections)
    cells = [c.frontier_cells for c in request.candidates]
    frame = core.occupancy.frame
    expected = [0] * 8
    for frontier in core.frontiers:
        x, z = frame.to_world(*frontier.representative)
        bearing = float(np.degrees(np.arctan2(x - 3.0, z - 2.0)) % 360.0)
        gaps = [abs((bearing - 45.0 * i + 180.0) % 360.0 - 180.0) for i in range(8)]
        for i, gap in enumerate(gaps):
            if gap <= 22.5:
                expected[i] += len(frontier.cells)
    assert cells == expected and sum(cells) > 0  # the door leads somewhere unexplored


def test_a_view_can_be_described_by_its_near_objects_only():
    views, detections = _viewpoint(0, 3.0, 2.0)
    ranged = detections.model_copy(update={"views": [v.model_copy(update={"detections": [
        d.model_copy(update={"range_m": 5.5 if d.label == "toilet" else 1.5}) for d in v.detections]})
        for v in detections.views]})
    near = MapperCore(MapperConfig(list_query_max_frontiers=0, view_objects_range_m=3.0), "robot0", "e1",
                      target="toilet")
    (request,) = near.integrate(views, ranged)
    assert request.candidates[0].objects == ["sink"] and request.candidates[3].objects == ["bed"]
    every = MapperCore(MapperConfig(list_query_max_frontiers=0), "robot0", "e1", target="toilet")
    (request,) = every.integrate(views, ranged)
    assert request.candidates[0].objects == ["toilet", "sink"]
    # Still remembered: the object memory takes every detection, whatever the prompt carries.
    near_state = near.state()
    assert sorted(o.label for o in near_state.objects) == ["bed", "sink", "toilet"]
