"""Two processes of the same service on one host (issue 12): the second takes a free port and is
still found by its peers; an explicit LGR_ZENOH_LISTEN that is taken is one clear line."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

import pytest

from lgr_cli.stack import free_port_block, private_env
from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import SettingsError
from lgr_common.messages import Health, PoseMessage, RobotPose
from lgr_common.settings import LgrSettings


def pose(x: float, robot: str) -> PoseMessage:
    return PoseMessage(robot_id=robot, episode_id="e", pose=RobotPose(x=x, z=0.0))


async def heard_from(publishers: dict[str, Bus], subscriber: Bus, timeout_s: float = 20.0) -> set[str]:
    """The robots whose poses `subscriber` received; each publisher publishes its own robot's."""
    subscription = subscriber.subscribe(keys.pose(), PoseMessage, latest=False)
    heard: set[str] = set()

    async def listen() -> None:
        while len(heard) < len(publishers):
            for robot, bus in publishers.items():
                bus.publish(keys.pose(robot), pose(1.0, robot))
            try:
                heard.add((await asyncio.wait_for(subscription.get(), 0.2)).message.robot_id)
            except asyncio.TimeoutError:
                continue

    try:
        await asyncio.wait_for(listen(), timeout_s)
    except asyncio.TimeoutError:
        pass
    subscription.close()
    return heard


async def test_a_second_service_of_a_kind_listens_on_a_free_port_and_is_found():
    settings = LgrSettings(zenoh_base_port=free_port_block(5))
    first = Bus.open(settings, service="ranker")
    second = Bus.open(settings, service="ranker")  # its default port is the first one's
    mapper = Bus.open(settings, service="mapper")
    tool = Bus.open(settings)  # `lgr status`: a random port, connected to the five defaults
    try:
        rankers = {"first": first, "second": second}
        assert await heard_from(rankers, mapper) == {"first", "second"}
        assert await heard_from(rankers, tool) == {"first", "second"}
    finally:
        for bus in (tool, mapper, second, first):
            bus.close()


async def test_an_explicit_listen_endpoint_that_is_taken_is_named():
    port = free_port_block(1)
    settings = LgrSettings(zenoh_listen=[f"tcp/127.0.0.1:{port}"])
    first = Bus.open(settings, service="ranker")
    try:
        with pytest.raises(SettingsError) as error:
            Bus.open(settings, service="ranker")
        (problem,) = error.value.problems
        assert problem.startswith(f"LGR_ZENOH_LISTEN='tcp/127.0.0.1:{port}': cannot listen there")
        assert "Traceback" not in problem and "\n" not in problem
    finally:
        first.close()


def test_two_navigator_services_on_one_host_both_run_and_report():
    env = private_env()
    processes = [subprocess.Popen([sys.executable, "-m", "lgr_cli", "navigator"], env=env, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
                 for _ in range(2)]

    async def heartbeats() -> set[int]:
        bus = Bus.open(LgrSettings(zenoh_base_port=int(env["LGR_ZENOH_BASE_PORT"])))
        pids: set[int] = set()
        try:
            subscription = bus.subscribe(keys.health("navigator", "*"), Health, latest=False)

            async def gather() -> None:
                while len(pids) < 2:
                    pids.add((await subscription.get()).message.pid)

            try:
                await asyncio.wait_for(gather(), 90)
            except asyncio.TimeoutError:
                pass
        finally:
            bus.close()
        return pids

    try:
        pids = asyncio.run(heartbeats())
        alive = [p.poll() is None for p in processes]
    finally:
        for process in processes:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        errors = [p.communicate(timeout=30)[1] for p in processes]
    assert alive == [True, True], errors
    assert pids == {p.pid for p in processes}, errors
    assert not any("ZError" in e or "Traceback" in e for e in errors), errors
