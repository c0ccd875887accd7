"""The mapper service over real Zenoh (two peers on loopback) with a real HTTP ranker stand-in:
pairing views with detections, the detections timeout, feedback, snapshots, several robots."""

from __future__ import annotations

import asyncio
import contextlib

import pytest

from lgr_common import keys, wire
from lgr_common.bus import Bus
from lgr_common.errors import QueryTimeout, RemoteError
from lgr_common.messages import FrontierFeedback, MapState, SnapshotQuery
from lgr_common.metrics import Counters
from lgr_common.settings import LgrSettings
from mapper_fake_ranker import FakeRanker
from mapper_scenes import detections_message, room, views_message

from lgr_mapper.ranker_client import RankerClient
from lgr_mapper.service import MapperService
from lgr_mapper.settings import MapperSettings

SCENE = room(6.0, 4.0, door=(2.5, 3.5))


@contextlib.asynccontextmanager
async def running(mesh, fake: FakeRanker, **values):
    settings = mesh.settings("mapper", MapperSettings, members=("test",), ranker_url=fake.url,
                             mapper_detections_timeout_s=values.pop("detections_timeout_s", 5.0), **values)
    counters = Counters()
    service_bus = Bus.open(settings, counters=counters)
    client = RankerClient(settings.ranker_url, timeout_s=2.0)
    service = MapperService(settings, settings.mapper_config(), service_bus, counters, None, client.rank)
    service.start()
    test_bus = Bus.open(mesh.settings("test", LgrSettings))
    try:
        await connected(test_bus)
        yield service, test_bus, counters
    finally:
        await service.close()
        await client.aclose()
        test_bus.close()
        service_bus.close()


async def connected(bus: Bus, robot: str = "probe") -> None:
    """Wait until the mapper answers queries (its subscriptions are declared by then too)."""
    for _ in range(100):
        try:
            await bus.query(keys.mapper("snapshot", robot), SnapshotQuery(), MapState, timeout_s=0.2)
            return
        except RemoteError:
            await asyncio.sleep(0.2)  # it answered; give its subscriptions a moment to spread
            return
        except QueryTimeout:
            await asyncio.sleep(0.05)
    raise AssertionError("the mapper never answered")


async def next_map(subscription, timeout: float = 10.0) -> MapState:
    received = await asyncio.wait_for(subscription.get(), timeout)
    return received.message


def _viewpoint(vp: int, x: float, z: float, robot: str = "robot0", episode: str = "e1"):
    views = views_message(SCENE, x, z, robot_id=robot, episode_id=episode, viewpoint=vp)
    return views, detections_message(views, {1: [("toilet", (3.0, 0.4, 5.5))]})


def _publish(bus: Bus, views, detections, robot: str = "robot0") -> None:
    bus.publish(keys.views(robot), views)
    bus.publish(keys.detections(robot), detections)


async def _start_episode(bus: Bus, robot: str = "robot0", episode: str = "e1") -> MapState:
    feedback = FrontierFeedback(episode_id=episode, target="toilet")
    return await bus.query(keys.mapper("feedback", robot), feedback, MapState, timeout_s=5.0)


async def test_views_and_detections_pair_in_either_order_and_a_map_is_published(mesh):
    with FakeRanker() as fake:
        async with running(mesh, fake) as (service, bus, counters):
            maps = bus.subscribe(keys.map_state("robot0"), MapState, latest=False)
            empty = await _start_episode(bus)
            assert empty.episode_id == "e1" and empty.grid_info.rows == 0
            views, detections = _viewpoint(0, 3.0, 2.0)
            bus.publish(keys.views("robot0"), views)
            await asyncio.sleep(0.3)  # the views wait for their detections
            bus.publish(keys.detections("robot0"), detections)
            first = await next_map(maps)
            views, detections = _viewpoint(1, 2.0, 3.0)
            bus.publish(keys.detections("robot0"), detections)  # this time the detections come first
            await asyncio.sleep(0.1)
            bus.publish(keys.views("robot0"), views)
            second = await next_map(maps)
    assert (first.viewpoint, second.viewpoint) == (0, 1)
    assert [o.label for o in second.objects] == ["toilet"] and second.objects[0].count == 2
    assert second.ranker_calls >= 2 and second.ranker_failures == 0
    assert fake.requests[0].target == "toilet" and fake.requests[0].candidates[1].objects == ["toilet"]
    assert counters.snapshot().get("detections_missing", 0) == 0


async def test_views_without_detections_are_integrated_after_the_timeout(mesh):
    with FakeRanker() as fake:
        async with running(mesh, fake, detections_timeout_s=0.3) as (service, bus, counters):
            maps = bus.subscribe(keys.map_state("robot0"), MapState, latest=False)
            await _start_episode(bus)
            bus.publish(keys.views("robot0"), _viewpoint(0, 3.0, 2.0)[0])
            state = await next_map(maps)
            assert state.viewpoint == 0 and state.objects == [] and state.frontiers
            assert counters.snapshot()["detections_missing"] == 1
            # Detections that arrive after their viewpoint was integrated are dropped, counted.
            bus.publish(keys.detections("robot0"), _viewpoint(0, 3.0, 2.0)[1])
            await asyncio.sleep(0.3)
            assert counters.snapshot()["detections_late"] == 1


async def test_feedback_snapshots_and_a_new_episode(mesh):
    with FakeRanker() as fake:
        async with running(mesh, fake) as (service, bus, counters):
            maps = bus.subscribe(keys.map_state("robot0"), MapState, latest=False)
            await _start_episode(bus)
            _publish(bus, *_viewpoint(0, 3.0, 2.0))
            published = await next_map(maps)
            snapshot = await bus.query(keys.mapper("snapshot", "robot0"), SnapshotQuery(episode_id="e1"), MapState)
            assert wire.encode(snapshot) == wire.encode(published)
            blocked = published.frontiers[0].id
            updated = await bus.query(keys.mapper("feedback", "robot0"),
                                      FrontierFeedback(episode_id="e1", unreachable=[blocked]), MapState)
            assert updated.unreachable == [blocked] and blocked not in [f.id for f in updated.frontiers]
            with pytest.raises(RemoteError, match="no map"):
                await bus.query(keys.mapper("feedback", "robot0"), FrontierFeedback(episode_id="nope"), MapState)
            with pytest.raises(RemoteError, match="no map"):
                await bus.query(keys.mapper("snapshot", "robot0"), SnapshotQuery(episode_id="nope"), MapState)
            fresh = await _start_episode(bus, episode="e2")  # a new episode id starts a new map
            assert fresh.episode_id == "e2" and fresh.frontiers == [] and fresh.ranker_calls == 0
            # A second run of e1 (the evaluator's retry, same id): its target feedback starts an
            # empty map, and the run's viewpoint 0 is integrated, not dropped as a repeat.
            await _start_episode(bus, episode="e1")
            _publish(bus, *_viewpoint(0, 3.0, 2.0))
            await next_map(maps)  # e2 published nothing; this is e1's
            again = await _start_episode(bus, episode="e1")
            assert again.episode_id == "e1" and again.grid_info.rows == 0 and again.ranker_calls == 0
            _publish(bus, *_viewpoint(0, 3.0, 2.0))
            rerun = await next_map(maps)
            assert wire.encode(rerun) == wire.encode(published)  # the same viewpoint, the same map
            assert counters.snapshot().get("views_duplicate", 0) == 0


async def test_a_run_does_not_take_the_detections_an_earlier_run_left_waiting(mesh):
    """Detections of a lost attempt whose views never came are not paired with the retry's views
    of the same (episode, viewpoint): the retry's target feedback drops them."""
    with FakeRanker() as fake:
        async with running(mesh, fake, detections_timeout_s=0.3) as (service, bus, counters):
            maps = bus.subscribe(keys.map_state("robot0"), MapState, latest=False)
            await _start_episode(bus)
            views, detections = _viewpoint(0, 3.0, 2.0)
            bus.publish(keys.detections("robot0"), detections)  # the attempt's; its views are lost
            await asyncio.sleep(0.3)
            await _start_episode(bus)  # the retry
            bus.publish(keys.views("robot0"), views)
            state = await next_map(maps)
    assert state.viewpoint == 0 and state.objects == []
    assert counters.snapshot()["detections_missing"] == 1


async def test_each_robot_has_its_own_map(mesh):
    with FakeRanker() as fake:
        async with running(mesh, fake) as (service, bus, counters):
            maps = {r: bus.subscribe(keys.map_state(r), MapState, latest=False) for r in ("r1", "r2")}
            for robot, (x, z) in (("r1", (3.0, 2.0)), ("r2", (1.0, 1.0))):
                await _start_episode(bus, robot=robot, episode=f"{robot}-e")
                _publish(bus, *_viewpoint(0, x, z, robot=robot, episode=f"{robot}-e"), robot=robot)
            one, two = await next_map(maps["r1"]), await next_map(maps["r2"])
    assert (one.robot_id, two.robot_id) == ("r1", "r2")
    assert (one.pose.x, two.pose.x) == (3.0, 1.0)
    assert one.grid.to_numpy().tobytes() != two.grid.to_numpy().tobytes()
