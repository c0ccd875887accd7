"""The Zenoh adapters of the navigator's ports, over real Zenoh peers on loopback."""

from __future__ import annotations

import asyncio

import pytest

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import QueryTimeout
from lgr_common.messages import (
    CaptureCommand,
    CaptureResult,
    FrontierFeedback,
    MapState,
    RobotPose,
    SnapshotQuery,
)
from lgr_navigator.adapters import MapFeed, BusMapper, BusSimulator

from tests.navigator.navigator_world import map_state, room

POSE = RobotPose(x=1.0, z=1.0)


async def answered(call, attempts: int = 40):
    """A first query may go out before the peer's queryable is known here: retry it."""
    for attempt in range(attempts):
        try:
            return await call()
        except QueryTimeout:
            if attempt == attempts - 1:
                raise


async def peers(mesh) -> tuple[Bus, Bus]:
    navigator = Bus.open(mesh.settings("navigator", members=("world",)))
    world = Bus.open(mesh.settings("world"))

    async def pong(query: SnapshotQuery, key: str) -> SnapshotQuery:
        return query

    world.queryable("lgr/test/ping", SnapshotQuery, pong)
    await answered(lambda: navigator.query("lgr/test/ping", SnapshotQuery(), SnapshotQuery, timeout_s=0.5))
    return navigator, world


async def test_map_after_waits_for_the_viewpoint_on_the_feed(mesh) -> None:
    navigator, world = await peers(mesh)
    try:
        feed = MapFeed(navigator)
        task = asyncio.ensure_future(feed.run())
        mapper = BusMapper(navigator, feed, "r1", timeout_s=10, poll_s=5)
        # The answer to the target feedback, before any viewpoint: it covers none.
        feed.offer("r1", before_any_viewpoint(map_state(room(), POSE, viewpoint=0, episode_id="ep")))
        first = asyncio.ensure_future(mapper.map_after("ep", 0))
        waiting = asyncio.ensure_future(mapper.map_after("ep", 1))
        await asyncio.sleep(0.3)
        assert not first.done()
        world.publish(keys.map_state("r1"), map_state(room(), POSE, viewpoint=0, episode_id="ep"))  # too early
        world.publish(keys.map_state("r2"), map_state(room(), POSE, viewpoint=1, episode_id="ep"))  # other robot
        await asyncio.sleep(0.3)
        assert not waiting.done()
        for _ in range(50):  # until the subscription is known to the publisher
            world.publish(keys.map_state("r1"), map_state(room(), POSE, viewpoint=1, episode_id="ep"))
            await asyncio.wait([waiting], timeout=0.2)
            if waiting.done():
                break
        state = await asyncio.wait_for(waiting, 5)
        assert (state.episode_id, state.viewpoint) == ("ep", 1)
        assert (await asyncio.wait_for(first, 5)).viewpoint == 0  # the first map with a grid
        task.cancel()
    finally:
        navigator.close()
        world.close()


async def test_a_lost_map_publication_is_recovered_by_snapshot(mesh) -> None:
    navigator, world = await peers(mesh)
    asked: list[SnapshotQuery] = []

    async def snapshot(query: SnapshotQuery, key: str) -> MapState:
        asked.append(query)
        return map_state(room(), POSE, viewpoint=2, episode_id="ep")

    try:
        world.queryable(keys.mapper("snapshot"), SnapshotQuery, snapshot)
        mapper = BusMapper(navigator, MapFeed(navigator), "r1", timeout_s=10, poll_s=0.2, query_timeout_s=0.5)
        state = await mapper.map_after("ep", 2)
        assert state.viewpoint == 2 and asked and asked[0].episode_id == "ep"
        with pytest.raises(QueryTimeout):
            await BusMapper(navigator, MapFeed(navigator), "r1", timeout_s=0.6, poll_s=0.2,
                              query_timeout_s=0.5).map_after("ep", 3)
    finally:
        navigator.close()
        world.close()


async def test_simulator_and_feedback_queries_reach_the_robots_keys(mesh) -> None:
    navigator, world = await peers(mesh)
    seen: list[str] = []

    async def capture(command: CaptureCommand, key: str) -> CaptureResult:
        seen.append(key)
        return CaptureResult(episode_id=command.episode_id, viewpoint=command.viewpoint, pose=POSE, views=8)

    async def feedback(message: FrontierFeedback, key: str) -> MapState:
        seen.append(key)
        return map_state(room(), POSE, episode_id=message.episode_id, unreachable=message.unreachable)

    try:
        world.queryable(keys.sim("capture"), CaptureCommand, capture)
        world.queryable(keys.mapper("feedback"), FrontierFeedback, feedback)
        simulator = BusSimulator(navigator, "r7", timeout_s=0.5)
        result = await answered(lambda: simulator.capture(CaptureCommand(episode_id="ep", viewpoint=3)))
        assert result.viewpoint == 3 and result.views == 8
        mapper = BusMapper(navigator, MapFeed(navigator), "r7", query_timeout_s=0.5)
        state = await answered(lambda: mapper.feedback(FrontierFeedback(episode_id="ep", unreachable=[4])))
        assert state.unreachable == [4]
        assert set(seen) == {"lgr/r7/sim/capture", "lgr/r7/mapper/feedback"}
    finally:
        navigator.close()
        world.close()


def before_any_viewpoint(state: MapState, site_map: bool = False) -> MapState:
    """The map of a run that has integrated no viewpoint yet (the answer to its target feedback):
    no grid, or a site map's grid (MRID)."""
    update = {"viewpoints": 0}
    if not site_map:
        update["grid_info"] = state.grid_info.model_copy(update={"rows": 0, "cols": 0})
    return state.model_copy(update=update)


async def test_a_runs_target_feedback_replaces_the_map_of_an_earlier_run_of_the_episode(mesh) -> None:
    """The evaluator's retry runs an episode again under its id: the answer to the retry's target
    feedback (its fresh map) replaces the lost attempt's, which must not pass for the retry's
    viewpoint 0, and neither does the fresh map, even with a site map's grid; a later feedback of
    the same run keeps the newer map."""
    navigator, world = await peers(mesh)

    async def feedback(message: FrontierFeedback, key: str) -> MapState:
        # A site episode's (MRID): the grid of the site's map, no viewpoint of this run in it.
        return before_any_viewpoint(map_state(room(), POSE, viewpoint=0, episode_id=message.episode_id), site_map=True)

    try:
        world.queryable(keys.mapper("feedback"), FrontierFeedback, feedback)
        feed = MapFeed(navigator)
        feed.offer("r1", map_state(room(), POSE, viewpoint=3, episode_id="ep"))  # the lost attempt's
        mapper = BusMapper(navigator, feed, "r1", timeout_s=0.6, poll_s=0.2, query_timeout_s=0.5)
        assert (await mapper.map_after("ep", 0)).viewpoint == 3
        await answered(lambda: mapper.feedback(FrontierFeedback(episode_id="ep", target="toilet")))
        with pytest.raises(QueryTimeout):
            await mapper.map_after("ep", 0)
        feed.offer("r1", map_state(room(), POSE, viewpoint=1, episode_id="ep"))
        await mapper.feedback(FrontierFeedback(episode_id="ep", unreachable=[2]))  # answers viewpoint 0
        assert (await mapper.map_after("ep", 1)).viewpoint == 1
    finally:
        navigator.close()
        world.close()
