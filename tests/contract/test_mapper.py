"""Contract of the mapper service (a real `lgr_mapper` process, and its `main` in this process on
Zenoh peers and on the LoopbackBus): what it publishes validates against the lgr_common models,
and it accepts and survives what it subscribes to."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import QueryTimeout, RemoteError
from lgr_common.geometry import GridFrame
from lgr_common.messages import CellState, FrontierFeedback, Health, MapState, PoseMessage, RobotPose, SnapshotQuery
from lgr_common.settings import LgrSettings

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mapper"))
from mapper_scenes import detections_message, room, views_message  # noqa: E402


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _first_feedback(bus: Bus) -> None:
    """Until the mapper answers (Zenoh peers need a moment to connect; the loopback answers the
    first): the feedback with a target also starts episode e1's map."""
    for _ in range(100):
        try:
            await bus.query(keys.mapper("feedback", "robot0"), FrontierFeedback(episode_id="e1", target="toilet"),
                            MapState, timeout_s=0.5)
            return
        except QueryTimeout:
            await asyncio.sleep(0.1)


async def _bad_input_then_a_map(bus: Bus, maps) -> MapState:
    """Garbage and a truncated frame on every key, a message of robot0 on robot1's key and an
    invalid query (all refused), then valid views and detections: the map they make."""
    for key in (keys.views("robot0"), keys.pose("robot0"), keys.detections("robot0")):
        bus.publish_bytes(key, b"garbage")
        bus.publish_bytes(key, b"LGR\x01\xff\xff\xff\xff")
    views = views_message(room(6.0, 4.0, door=(2.5, 3.5)), 3.0, 2.0)
    bus.publish(keys.views("robot1"), views)  # a message of robot0 on robot1's key: dropped
    with pytest.raises(RemoteError):
        await bus.query(keys.mapper("snapshot", "robot0"), PoseMessage(robot_id="robot0", episode_id="e1",
                                                                        pose=RobotPose(x=0, z=0)), MapState)
    bus.publish(keys.views("robot0"), views)
    bus.publish(keys.detections("robot0"), detections_message(views, {0: [("sink", (3.0, 0.8, 3.5))]}))
    state = (await asyncio.wait_for(maps.get(), 20)).message
    assert state.viewpoint == 0 and state.frontiers and state.ranker_failures == state.ranker_calls > 0
    return state


async def _a_bump_reaches_the_map(bus: Bus) -> None:
    bump = PoseMessage(robot_id="robot0", episode_id="e1", pose=RobotPose(x=3.0, z=2.5), bumped=True,
                       contact_xz=(3.0, 2.8))
    bus.publish(keys.pose("robot0"), bump)
    for _ in range(50):
        snapshot = await bus.query(keys.mapper("snapshot", "robot0"), SnapshotQuery(), MapState)
        frame = GridFrame.from_info(snapshot.grid_info)
        if snapshot.grid.to_numpy()[frame.to_cell(3.0, 2.8)] == CellState.OCCUPIED:
            return
        await asyncio.sleep(0.1)
    raise AssertionError("the bumper contact never reached the map")


@pytest.mark.slow
async def test_the_mapper_publishes_valid_maps_and_survives_bad_input(mesh):
    env = {**os.environ, **mesh.env("mapper", members=("test",)), "LGR_LOG_LEVEL": "WARNING",
           "LGR_RANKER_URL": f"http://127.0.0.1:{_closed_port()}",  # the ranker is down: degraded mode
           "LGR_MAPPER_DETECTIONS_TIMEOUT_S": "0.5", "LGR_HEARTBEAT_S": "0.2"}
    process = subprocess.Popen([sys.executable, "-m", "lgr_mapper"], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    bus = Bus.open(mesh.settings("test", LgrSettings))
    try:
        health = bus.subscribe(keys.health("mapper"), Health)
        maps = bus.subscribe(keys.map_state("robot0"), MapState, latest=False)
        beat = (await asyncio.wait_for(health.get(), 30)).message
        while beat.status == "starting":
            beat = (await asyncio.wait_for(health.get(), 10)).message
        assert beat.service == "mapper" and beat.status == "ok"
        await _first_feedback(bus)
        await asyncio.sleep(0.3)
        state = await _bad_input_then_a_map(bus, maps)
        assert state.grid.to_numpy().shape == (state.grid_info.rows, state.grid_info.cols)
        assert state.score_map.to_numpy().dtype == np.float32
        await _a_bump_reaches_the_map(bus)

        await asyncio.sleep(0.5)
        beat = (await asyncio.wait_for(health.get(), 10)).message
        assert beat.status == "degraded" and "ranker" in beat.detail
        counters = beat.counters
        assert sum(v for k, v in counters.items() if k.startswith("bus_invalid")) >= 6
        assert counters['input_rejected{kind="robot_mismatch"}'] == 1
        assert counters["bumps"] == 1 and counters["ranker_failures"] >= 1
        assert process.poll() is None  # still running
    finally:
        bus.close()
        process.terminate()
        try:
            process.wait(timeout=10)
        finally:
            if process.poll() is None:
                process.kill()
    assert process.returncode == 0


async def test_the_service_main_on_either_bus_maps_and_survives_bad_input(mesh, buses):
    """The same `main` the process runs, in this process on Zenoh peers and on the LoopbackBus (no
    socket): valid views and detections become a valid map, garbage and a message on another
    robot's key are dropped and counted, a bump reaches the map, a ranker that is down degrades."""
    from lgr_common.metrics import Counters
    from lgr_common.service import ServiceContext
    from lgr_mapper.service import main as service_main
    from lgr_mapper.settings import MapperSettings

    settings = mesh.settings("mapper", MapperSettings, members=("test",), redis_url=None,
                             ranker_url=f"http://127.0.0.1:{_closed_port()}", mapper_detections_timeout_s=0.5)
    counters = Counters()
    bus = buses.open(settings, service="mapper", counters=counters)
    ctx = ServiceContext(name="mapper", settings=settings, bus=bus, counters=counters, stop=asyncio.Event())
    await service_main(ctx)
    client = buses.open(mesh.settings("test"))
    try:
        maps = client.subscribe(keys.map_state("robot0"), MapState, latest=False)
        await _first_feedback(client)
        state = await _bad_input_then_a_map(client, maps)
        assert [o.label for o in state.objects] == ["sink"]
        await _a_bump_reaches_the_map(client)
        assert sum(counters.get("bus_invalid", key_expr=k) for k in (keys.views(), keys.pose(), keys.detections())) == 6
        assert counters.get("input_rejected", kind="robot_mismatch") == 1
        assert counters.get("bumps") == 1 and counters.get("ranker_failures") >= 1
        assert ctx.status == "degraded" and "ranker" in ctx.detail
    finally:
        client.close()
        await ctx._close()
        bus.close()
