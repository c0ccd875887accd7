"""The ranker client over real HTTP (a local server speaking the contract), and degraded mode."""

from __future__ import annotations

import socket

import pytest

from lgr_common.messages import RankCandidate, RankRequest
from mapper_fake_ranker import FakeRanker
from mapper_scenes import detections_message, room, views_message

from lgr_mapper.config import MapperConfig
from lgr_mapper.core import MapperCore, process_viewpoint
from lgr_mapper.ranker_client import RankerClient, RankerUnavailable

def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


REQUEST = RankRequest(target="toilet", candidates=[RankCandidate(id="v0", objects=["bed"]),
                                                   RankCandidate(id="v1", objects=["sink", "towel"])],
                      request_id="r1")


async def test_a_request_is_answered_and_the_bearer_token_sent():
    with FakeRanker(token="s3cret") as fake:
        client = RankerClient(fake.url, timeout_s=5.0, auth_token="s3cret")
        response = await client.rank(REQUEST)
        await client.aclose()
    assert response.ranking == ["v1", "v0"]
    assert fake.requests == [REQUEST] and fake.auth_headers == ["Bearer s3cret"]
    assert response.knowledge == pytest.approx({"v1": 2 / 3, "v0": 1 / 3})  # /v2/rank: with knowledge


async def test_a_ranker_of_before_v2_is_asked_on_v1_from_then_on():
    with FakeRanker(old=True) as fake:
        client = RankerClient(fake.url, timeout_s=5.0)
        first = await client.rank(REQUEST)
        second = await client.rank(REQUEST)
        await client.aclose()
    assert first.ranking == second.ranking == ["v1", "v0"] and first.knowledge is None
    assert len(fake.auth_headers) == 3  # /v2 (404), /v1, then /v1 alone
    assert client.url.endswith("/v1/rank")


@pytest.mark.parametrize("old", [False, True])
async def test_the_knowledge_source_fuses_magnitudes_or_the_old_rankers_normalised_ranks(old):
    scene = room(6.0, 4.0, door=(2.5, 3.5))
    with FakeRanker(old=old) as fake:
        client = RankerClient(fake.url, timeout_s=2.0)
        core = MapperCore(MapperConfig(score_source="knowledge"), "robot0", "e1", target="toilet")
        views = views_message(scene, 3.0, 2.0)
        fake.knowledge = {f"v{i}": p for i, p in enumerate([0.72, 0.04] + [0.04] * 6)}
        state = await process_viewpoint(core, views, detections_message(views, {2: [("sink", (5.0, 0.8, 2.0))]}),
                                        client.rank)
        await client.aclose()
    top = state.score_map.to_numpy().max()
    # The new ranker's P(target | view) as it is; the old one's ranking as 1/r over sum(1/r).
    assert top == pytest.approx(0.72 if not old else 1.0 / sum(1.0 / r for r in range(1, 9)), rel=1e-5)


@pytest.mark.parametrize("mode, message", [("error", "answered 503"), ("garbage", "invalid body"),
                                           ("slow", "timed out")])
async def test_every_failure_is_a_ranker_unavailable(mode, message):
    with FakeRanker() as fake:
        fake.mode, fake.delay_s = mode, 1.0
        client = RankerClient(fake.url, timeout_s=0.3)
        with pytest.raises(RankerUnavailable, match=message):
            await client.rank(REQUEST)
        await client.aclose()


async def test_a_wrong_token_and_a_closed_port_are_ranker_unavailable():
    with FakeRanker(token="right") as fake:
        client = RankerClient(fake.url, auth_token="wrong")
        with pytest.raises(RankerUnavailable, match="401"):
            await client.rank(REQUEST)
        await client.aclose()
    client = RankerClient(f"http://127.0.0.1:{_closed_port()}", timeout_s=1.0)
    with pytest.raises(RankerUnavailable, match="unreachable"):
        await client.rank(REQUEST)
    await client.aclose()


async def test_an_outage_over_http_scores_neutrally_is_counted_and_recovers():
    scene = room(6.0, 4.0, door=(2.5, 3.5))
    with FakeRanker() as fake:
        client = RankerClient(fake.url, timeout_s=2.0)
        core = MapperCore(MapperConfig(), "robot0", "e1", target="toilet")
        fake.mode = "error"
        views = views_message(scene, 3.0, 2.0)
        state = await process_viewpoint(core, views, detections_message(views, {2: [("sink", (5.0, 0.8, 2.0))]}),
                                        client.rank)
        assert state.ranking.status == "neutral" and state.ranker_failures == state.ranker_calls > 0
        assert not state.score_map.to_numpy().any()
        fake.mode = "ok"
        views = views_message(scene, 2.0, 3.0, viewpoint=1)
        state = await process_viewpoint(core, views, detections_message(views, {2: [("sink", (5.0, 0.8, 2.0))]}),
                                        client.rank)
        await client.aclose()
    assert state.ranking.status == "ok" and state.ranking.ranking[0] == 2  # the view with objects first
    assert state.ranker_calls > state.ranker_failures
    assert state.score_map.to_numpy().max() == pytest.approx(1.0)
