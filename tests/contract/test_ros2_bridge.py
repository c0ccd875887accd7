"""The ROS 2 bridge on LGR's bus (real Zenoh peers and the LoopbackBus): it answers the robot
commands of its own robot id only, with results that validate against the lgr_common models,
refuses what is not a command, survives garbage on the map key, and forwards a valid map to the
robot (here a bare robot-side router with no ROS graph: every command fails cleanly, with an
error that names what is missing)."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
import zenoh
from lgr_common import keys, wire
from lgr_common.errors import ErrorCode, QueryTimeout, RemoteError
from lgr_common.messages import CaptureCommand, CaptureResult, CellState, MoveCommand, MoveResult, RobotPose
from lgr_common.metrics import Counters
from lgr_common.service import ServiceContext

from lgr_ros2_bridge import service as bridge_service
from lgr_ros2_bridge.settings import Ros2BridgeSettings

from tests.conftest import free_port
from tests.navigator.navigator_world import map_state


@pytest.fixture
async def bridge(mesh, buses):
    port = free_port()
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    config.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(config)
    settings = mesh.settings("ros2-bridge", Ros2BridgeSettings, members=("client",), robot_id="robot7",
                             ros2_connect=[f"tcp/127.0.0.1:{port}"])
    counters = Counters()
    bus = buses.open(settings, service="ros2-bridge", counters=counters)
    ctx = ServiceContext(name="ros2-bridge", settings=settings, bus=bus, counters=counters, stop=asyncio.Event())
    bridge_service.start(ctx, settings)
    client = buses.open(mesh.settings("client"))
    yield ctx, client
    client.close()
    await ctx._close()
    bus.close()
    router.close()


async def ask(client, key, request, model):
    deadline = asyncio.get_running_loop().time() + 15
    while True:
        try:
            return await client.query(key, request, model, timeout_s=5)
        except QueryTimeout:
            if asyncio.get_running_loop().time() > deadline:
                raise
            await asyncio.sleep(0.2)


async def test_commands_without_a_robot_graph_fail_cleanly(bridge) -> None:
    ctx, client = bridge
    captured = await ask(client, keys.sim("capture", "robot7"), CaptureCommand(episode_id="e", viewpoint=0),
                         CaptureResult)
    assert captured.error is not None and captured.error.code == ErrorCode.NO_EPISODE
    assert "no pose from the robot yet on /odom" in captured.error.message
    moved = await ask(client, keys.sim("move", "robot7"), MoveCommand(episode_id="e", waypoints=[(1.0, 1.0)]),
                      MoveResult)
    assert moved.error is not None and moved.error.code == ErrorCode.NO_EPISODE
    with pytest.raises(RemoteError) as exc:  # not a command at all
        await client.query(keys.sim("move", "robot7"), CaptureCommand(episode_id="e", viewpoint=0), MoveResult)
    assert exc.value.remote.code == ErrorCode.INVALID_MESSAGE
    with pytest.raises(QueryTimeout):  # another robot's commands are not the bridge's
        await client.query(keys.sim("capture", "robot8"), CaptureCommand(episode_id="e", viewpoint=0), CaptureResult,
                           timeout_s=1.0)
    assert ctx.status == "ok"


async def test_garbage_on_the_map_key_is_counted_and_a_valid_map_is_forwarded(bridge) -> None:
    ctx, client = bridge
    await ask(client, keys.sim("capture", "robot7"), CaptureCommand(episode_id="e", viewpoint=0), CaptureResult)
    client.publish_bytes(keys.map_state("robot7"), b"garbage")
    grid = np.full((4, 5), CellState.FREE, np.uint8)
    state = map_state(grid, RobotPose(x=0.0, z=0.0)).model_copy(update={"robot_id": "robot7"})
    assert wire.decode(type(state), wire.encode(state)) == state
    for _ in range(100):
        client.publish(keys.map_state("robot7"), state)
        if ctx.counters.get("ros2_published", topic="/lgr/map") >= 1:
            break
        await asyncio.sleep(0.05)
    assert ctx.counters.get("ros2_published", topic="/lgr/map") >= 1
    assert ctx.counters.total("bus_invalid") >= 1
