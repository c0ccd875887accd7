"""The simulator service over real Zenoh peers on loopback and over the in-memory LoopbackBus
(each in-process case runs on both): what it publishes validates against the lgr_common
models, it answers every command for every robot id, and it survives garbage."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

import pytest
from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import ErrorCode, QueryTimeout, RemoteError
from lgr_common.messages import (
    CaptureCommand,
    CaptureResult,
    EpisodesQuery,
    EpisodesResult,
    Health,
    HouseRef,
    JudgeQuery,
    JudgeResult,
    MoveCommand,
    MoveResult,
    PoseMessage,
    ResetCommand,
    ResetResult,
    ViewsMessage,
)
from lgr_common.metrics import Counters
from lgr_common.service import ServiceContext
from lgr_simulator.service import main as service_main
from lgr_simulator.settings import SimulatorSettings

from tests.conftest import HOUSES, REPO

HOUSE = HouseRef(house_id="small", path=str(HOUSES / "procthor_kitchen_living_mq8.json"))


@pytest.fixture
async def service(mesh, buses, request):
    robots = getattr(request, "param", [])
    settings = mesh.settings("simulator", SimulatorSettings, members=("client",), sim_renderer="tiny", sim_robots=robots)
    counters = Counters()
    bus = buses.open(settings, service="simulator", counters=counters)
    ctx = ServiceContext(name="simulator", settings=settings, bus=bus, counters=counters, stop=asyncio.Event())
    await service_main(ctx)
    client = buses.open(mesh.settings("client"))
    yield ctx, client
    client.close()
    await ctx._close()
    bus.close()


async def ask(client: Bus, command: str, robot: str, request, model, timeout_s: float = 30.0):
    """Query, retrying while the peers are still connecting."""
    deadline = asyncio.get_running_loop().time() + 15
    while True:
        try:
            return await client.query(keys.sim(command, robot), request, model, timeout_s=timeout_s)
        except QueryTimeout:
            if asyncio.get_running_loop().time() > deadline:
                raise


async def start(client: Bus, robot: str, episode: str):
    episodes = await ask(client, "episodes", robot, EpisodesQuery(house=HOUSE, count=1, seed=0, min_geodesic_m=1.0),
                         EpisodesResult)
    spec = episodes.episodes[0]
    reset = await ask(client, "reset", robot, ResetCommand(episode_id=episode, house=HOUSE, start=spec.start,
                                                           target=spec.target_type), ResetResult)
    assert reset.ok, reset.error
    return spec


async def test_commands_publish_valid_views_and_poses(service):
    ctx, client = service
    views = client.subscribe(keys.views(), ViewsMessage)
    poses = client.subscribe(keys.pose(), PoseMessage, latest=False)
    spec = await start(client, "r1", "ep-1")
    reset_pose = await asyncio.wait_for(poses.get(), 10)
    assert reset_pose.key == "lgr/r1/pose" and reset_pose.message.pose == spec.start

    capture = await ask(client, "capture", "r1", CaptureCommand(episode_id="ep-1", viewpoint=0), CaptureResult)
    assert capture.ok and capture.views == 8
    received = await asyncio.wait_for(views.get(), 10)
    assert received.key == "lgr/r1/views"
    assert received.message.episode_id == "ep-1" and len(received.message.views) == 8

    move = await ask(client, "move", "r1", MoveCommand(episode_id="ep-1", waypoints=[(spec.start.x + 20, spec.start.z)]),
                     MoveResult)
    assert move.bumped
    bumped = await asyncio.wait_for(poses.get(), 10)
    assert bumped.message.bumped and bumped.message.pose == move.pose
    judged = await ask(client, "judge", "r1", JudgeQuery(episode_id="ep-1"), JudgeResult)
    assert judged.ok and judged.path_length_m == pytest.approx(move.path_length_m)
    assert ctx.counters.get("sim_commands", command="capture") == 1
    assert ctx.counters.get("sim_bumps") == 1


async def test_each_robot_id_gets_its_own_simulator(service):
    ctx, client = service
    await start(client, "r1", "ep-a")
    await start(client, "r2", "ep-b")
    a = await ask(client, "capture", "r1", CaptureCommand(episode_id="ep-a", viewpoint=0), CaptureResult)
    b = await ask(client, "capture", "r2", CaptureCommand(episode_id="ep-a", viewpoint=0), CaptureResult)
    assert a.ok and b.error.code == ErrorCode.NO_EPISODE  # r2 runs ep-b, not ep-a
    assert ctx.counters.get("sim_command_errors", command="capture", code="no_episode") == 1


async def test_garbage_and_invalid_commands_are_answered_with_errors_and_it_keeps_serving(service):
    ctx, client = service
    await start(client, "r1", "ep-1")
    future = asyncio.get_running_loop().create_future()

    def on_reply(ok: bool, payload: bytes) -> None:
        future.done() or future.set_result(not ok)

    client.transport.get(keys.sim("move", "r1"), b"\x00garbage", 10, on_reply, lambda: None)
    assert await asyncio.wait_for(future, 15)
    with pytest.raises(RemoteError) as caught:
        await ask(client, "capture", "r1", ResetCommand.model_construct(), CaptureResult)
    assert caught.value.code == ErrorCode.INVALID_MESSAGE
    capture = await ask(client, "capture", "r1", CaptureCommand(episode_id="ep-1", viewpoint=2), CaptureResult)
    assert capture.ok
    assert ctx.counters.total("bus_invalid") >= 2


async def test_a_malformed_inline_house_is_an_error_result(service):
    _, client = service
    bad = HouseRef(house_id="bad", house={"walls": []})
    result = await ask(client, "episodes", "r1", EpisodesQuery(house=bad, count=1, seed=0), EpisodesResult)
    assert result.error.code == ErrorCode.INVALID_HOUSE and "rooms" in result.error.message


@pytest.mark.parametrize("service", [["r1"]], indirect=True)
async def test_a_process_limited_to_some_robots_leaves_the_others_to_another_process(service):
    _, client = service
    await start(client, "r1", "ep-1")
    with pytest.raises(QueryTimeout):
        await client.query(keys.sim("episodes", "r2"), EpisodesQuery(house=HOUSE, count=1, seed=0), EpisodesResult,
                           timeout_s=1.0)


@pytest.mark.slow
async def test_the_service_process_heartbeats_answers_and_stops_cleanly(mesh):
    env = {**os.environ, **mesh.env("simulator", members=("client",)), "LGR_ROBOT_ID": "r9"}
    process = await asyncio.create_subprocess_exec(sys.executable, "-m", "lgr_simulator", cwd=REPO, env=env,
                                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    client = Bus.open(mesh.settings("client"))
    try:
        health = client.subscribe(keys.health("simulator"), Health)
        beat = await asyncio.wait_for(health.get(), 30)
        assert beat.message.service == "simulator"
        await start(client, "r9", "ep-1")
        process.send_signal(signal.SIGTERM)
        assert await asyncio.wait_for(process.wait(), 30) == 0
    finally:
        client.close()
        if process.returncode is None:
            process.kill()
            await process.wait()


async def test_episodes_carry_their_stratum_when_asked(service):
    """Issue 32: `EpisodesQuery(strata=True)` answers each episode with its stratum over the bus;
    without it, the answer is the first shape (no stratum in the JSON)."""
    ctx, client = service
    plain = await ask(client, "episodes", "r1", EpisodesQuery(house=HOUSE, count=4, seed=0), EpisodesResult)
    asked = await ask(client, "episodes", "r1", EpisodesQuery(house=HOUSE, count=4, seed=0, strata=True),
                      EpisodesResult)
    assert all(e.stratum is None and e.wrong_branches is None for e in plain.episodes)
    assert all(e.stratum in ("start_room", "no_decision", "decision") and e.wrong_branches is not None
               for e in asked.episodes)
    assert [e.model_copy(update={"stratum": None, "wrong_branches": None}) for e in asked.episodes] == plain.episodes
