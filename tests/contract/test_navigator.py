"""The navigator service over real Zenoh (a process; and its `main` in this process on Zenoh peers
and on the LoopbackBus): it answers `lgr/{r}/navigator/run` for any robot id
with a valid NavigateResult, driving fake simulator and mapper queryables (a tiny grid world in
this process); it drops (and counts) garbage on the map key it subscribes to, refuses an invalid
command and a second run for a busy robot, and keeps serving."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

import pytest

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import QueryTimeout, RemoteError
from lgr_common.messages import (
    CaptureCommand,
    FrontierFeedback,
    Health,
    MapState,
    MoveCommand,
    NavigateCommand,
    NavigateResult,
    RobotPose,
    SnapshotQuery,
)

from tests.navigator.navigator_world import FakeSim, map_state, room, target

pytestmark = pytest.mark.slow


class FakeRobots:
    """Simulator and mapper of several robots behind the real queryable keys: after each
    capture the 'mapper' publishes the map of that viewpoint (the target in sight)."""

    def __init__(self, bus: Bus, move_delay_s: float = 0.0) -> None:
        self.bus, self.move_delay_s = bus, move_delay_s
        self.sims: dict[str, FakeSim] = {}
        self.feedbacks: list[tuple[str, FrontierFeedback]] = []
        self.states: dict[str, MapState] = {}
        bus.queryable(keys.sim("capture"), CaptureCommand, self.capture)
        bus.queryable(keys.sim("move"), MoveCommand, self.move)
        bus.queryable(keys.mapper("feedback"), FrontierFeedback, self.feedback)
        bus.queryable(keys.mapper("snapshot"), SnapshotQuery, self.snapshot)

    def sim(self, robot: str) -> FakeSim:
        return self.sims.setdefault(robot, FakeSim(room(), RobotPose(x=0.6, z=2.0)))

    def state(self, robot: str, episode_id: str, viewpoint: int) -> MapState:
        return map_state(room(), self.sim(robot).pose, viewpoint=viewpoint, episode_id=episode_id,
                         objects=[target("toilet", 3.5, 2.0)]).model_copy(update={"robot_id": robot})

    async def capture(self, command: CaptureCommand, key: str):
        robot = keys.robot_of(key)
        result = await self.sim(robot).capture(command)
        self.states[robot] = self.state(robot, command.episode_id, command.viewpoint)
        self.bus.publish(keys.map_state(robot), self.states[robot])
        return result

    async def move(self, command: MoveCommand, key: str):
        await asyncio.sleep(self.move_delay_s)
        return await self.sim(keys.robot_of(key)).move(command)

    async def feedback(self, feedback: FrontierFeedback, key: str):
        robot = keys.robot_of(key)
        self.feedbacks.append((robot, feedback))
        return self.states.get(robot) or self.state(robot, feedback.episode_id, 0)

    async def snapshot(self, query: SnapshotQuery, key: str):
        return self.states[keys.robot_of(key)]


@pytest.fixture
async def navigator_service(mesh):
    """The service as a process, and the fake robots it drives (declared before it starts, so
    it knows their queryables by the time it reports healthy)."""
    bus = Bus.open(mesh.settings("test", members=("navigator",)))
    robots = FakeRobots(bus)
    env = {**os.environ, **mesh.env("navigator"), "LGR_NAVIGATOR_SNAPSHOT_POLL_S": "1"}
    service = subprocess.Popen([sys.executable, "-m", "lgr_cli", "navigator"], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        health = bus.subscribe(keys.health("navigator"), Health)

        async def ok() -> None:
            while (await health.get()).message.status != "ok":
                pass
        await asyncio.wait_for(ok(), 60)
        yield bus, service, robots
    finally:
        if service.poll() is None:
            service.send_signal(signal.SIGTERM)
            try:
                service.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                service.kill()
        bus.close()


async def test_run_answers_a_valid_result_for_any_robot(navigator_service) -> None:
    bus, service, robots = navigator_service
    command = NavigateCommand(episode_id="ep-a", target="toilet", policy="lgr-fused")
    results = await asyncio.gather(
        bus.query(keys.navigator("run", "alpha"), command, NavigateResult, timeout_s=60),
        bus.query(keys.navigator("run", "beta"), command.model_copy(update={"episode_id": "ep-b"}), NavigateResult,
                  timeout_s=60))
    for robot, result in zip(("alpha", "beta"), results):
        assert result.ok and result.stop_reason == "target_reached" and result.target_seen
        assert result.path_length_m == pytest.approx(robots.sims[robot].driven_m)
        assert result.final_pose is not None and result.final_pose.x > 2.0
    # Each robot told its own mapper the target before its first viewpoint.
    assert {(r, f.episode_id, f.target) for r, f in robots.feedbacks if f.target} == {
        ("alpha", "ep-a", "toilet"), ("beta", "ep-b", "toilet")}


async def test_garbage_maps_are_dropped_and_counted(navigator_service) -> None:
    bus, service, robots = navigator_service
    health = bus.subscribe(keys.health("navigator"), Health)
    invalid = 'bus_invalid{key_expr="lgr/*/map"}'

    async def counted() -> Health:
        while True:
            bus.publish_bytes(keys.map_state("alpha"), b"LGR\x01 not a map")
            beat = (await health.get()).message
            if beat.counters.get(invalid, 0) >= 1:
                return beat
    beat = await asyncio.wait_for(counted(), 30)
    assert beat.status == "ok"
    result = await bus.query(keys.navigator("run", "alpha"), NavigateCommand(episode_id="ep-g", target="toilet"),
                             NavigateResult, timeout_s=60)
    assert result.stop_reason == "target_reached" and service.poll() is None


async def test_invalid_and_concurrent_runs_are_refused_and_the_service_keeps_serving(navigator_service) -> None:
    bus, service, robots = navigator_service
    robots.move_delay_s = 1.0
    with pytest.raises(RemoteError) as invalid:
        await bus.query(keys.navigator("run", "alpha"), SnapshotQuery(), NavigateResult, timeout_s=10)
    assert invalid.value.remote.code == "invalid_message"
    command = NavigateCommand(episode_id="ep-1", target="toilet", policy="nearest")
    first = asyncio.ensure_future(bus.query(keys.navigator("run", "alpha"), command, NavigateResult, timeout_s=60))
    await asyncio.sleep(0.5)
    with pytest.raises(RemoteError, match="already driving"):
        await bus.query(keys.navigator("run", "alpha"), command, NavigateResult, timeout_s=10)
    assert (await first).stop_reason == "target_reached"
    unknown = await bus.query(keys.navigator("run", "alpha"), command.model_copy(update={"policy": "teleport"}),
                              NavigateResult, timeout_s=10)
    assert unknown.stop_reason == "error" and "teleport" in unknown.error.message
    assert service.poll() is None


async def test_the_service_main_on_either_bus_drives_counts_garbage_and_refuses(mesh, buses) -> None:
    """The same `main` the process runs, in this process on Zenoh peers and on the LoopbackBus (no
    socket), driving the fake robots: a run reaches the target, a garbage map is dropped and
    counted, an invalid command and a second run of a busy robot are refused."""
    from lgr_common.metrics import Counters
    from lgr_common.service import ServiceContext
    from lgr_navigator.service import main as service_main
    from lgr_navigator.settings import NavigatorSettings

    settings = mesh.settings("navigator", NavigatorSettings, members=("test",), navigator_snapshot_poll_s=1.0)
    counters = Counters()
    bus = buses.open(settings, service="navigator", counters=counters)
    client = buses.open(mesh.settings("test"))
    robots = FakeRobots(client, move_delay_s=1.0)
    ctx = ServiceContext(name="navigator", settings=settings, bus=bus, counters=counters, stop=asyncio.Event())
    await service_main(ctx)
    try:
        for _ in range(100):  # Zenoh peers need a moment to connect; the loopback answers the first
            try:
                with pytest.raises(RemoteError) as invalid:
                    await client.query(keys.navigator("run", "alpha"), SnapshotQuery(), NavigateResult, timeout_s=1)
                break
            except QueryTimeout:
                await asyncio.sleep(0.1)
        assert invalid.value.remote.code == "invalid_message"
        client.publish_bytes(keys.map_state("alpha"), b"LGR\x01 not a map")
        command = NavigateCommand(episode_id="ep-1", target="toilet", policy="lgr-fused")
        run = client.query(keys.navigator("run", "alpha"), command, NavigateResult, timeout_s=60)
        first = asyncio.ensure_future(run)
        await asyncio.sleep(0.5)
        with pytest.raises(RemoteError, match="already driving"):
            await client.query(keys.navigator("run", "alpha"), command, NavigateResult, timeout_s=10)
        result = await first
        assert result.ok and result.stop_reason == "target_reached" and result.target_seen
        assert result.path_length_m == pytest.approx(robots.sims["alpha"].driven_m)
        assert counters.get("bus_invalid", key_expr=keys.map_state()) == 1
        assert counters.get("episodes", policy="lgr-fused", stop="target_reached") == 1
    finally:
        await ctx._close()
        bus.close()
        client.close()
