"""Contract of the perception service process (`lgr perception`): what it publishes on
`lgr/{r}/detections` validates as DetectionsMessage with the ids of the views it answers, and
it survives whatever arrives on `lgr/{r}/views` (garbage, another message type, a corrupt
payload, views without segmentation), counting each, and keeps serving."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

from lgr_common import keys, wire
from lgr_common.bus import Bus
from lgr_common.messages import DetectionsMessage, Health, PoseMessage, RobotPose

from tests.perception.perception_scenes import Box, views_message

SCENE = [Box.at(1, "Chair", 0.3, 2.0, (0.5, 0.9, 0.5)), Box.at(2, "Toilet", 2.0, 0.4, (0.4, 0.8, 0.6))]


async def until(subscription, predicate, timeout_s: float = 60.0):
    async with asyncio.timeout(timeout_s):
        while True:
            received = await subscription.get()
            if predicate(received.message):
                return received


async def test_perception_publishes_valid_detections_and_survives_bad_views(mesh):
    bus = Bus.open(mesh.settings("test", members=("perception",)))
    env = {**os.environ, **mesh.env("perception"), "LGR_PERCEPTION_NOISE": "perfect"}
    service = await asyncio.create_subprocess_exec(sys.executable, "-m", "lgr_cli", "perception", env=env,
                                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        health = bus.subscribe(keys.health("perception"), Health)
        detections = bus.subscribe(keys.detections(), DetectionsMessage, latest=False)
        await until(health, lambda h: h.status == "ok")

        good = views_message(SCENE, episode_id="contract", viewpoint=2, robot_id="robot-ok", headings=(0.0, 90.0))
        corrupt_depth = good.views[1].depth.model_copy(update={"data": good.views[1].depth.data[:40]})
        corrupt = good.model_copy(update={"robot_id": "robot-corrupt", "views": [
            good.views[0], good.views[1].model_copy(update={"depth": corrupt_depth})]})
        bare = good.model_copy(update={"robot_id": "robot-bare", "views": [
            v.model_copy(update={"instances": None, "instance_labels": {}}) for v in good.views]})
        # one robot id each: the latest-only subscription keeps one pending frame per key
        bus.publish_bytes(keys.views("robot-garbage"), b"\x00garbage, not a frame")
        bus.publish(keys.views("robot-type"), PoseMessage(robot_id="robot-type", episode_id="e", pose=RobotPose(x=0, z=0)))
        bus.publish(keys.views("robot-corrupt"), corrupt)
        bus.publish(keys.views("robot-bare"), bare)
        served = await until(health, lambda h: h.counters.get('perception_dropped{reason="corrupt"}', 0) >= 1
                             and h.counters.get('bus_invalid{key_expr="lgr/*/views"}', 0) >= 2
                             and h.counters.get("perception_views", 0) >= 1)
        assert served.message.status == "ok"
        assert served.message.counters["perception_views_without_instances"] == 2

        bus.publish(keys.views("robot-ok"), good)
        seen = {}
        async with asyncio.timeout(30):
            while {"robot-ok", "robot-bare"} - seen.keys():
                received = await detections.get()
                seen[received.message.robot_id] = received
        assert set(seen) == {"robot-ok", "robot-bare"}  # nothing for the dropped frames
        assert seen["robot-ok"].key == keys.detections("robot-ok")
        message = seen["robot-ok"].message
        assert (message.episode_id, message.viewpoint, message.pose) == ("contract", 2, good.pose)
        assert message.detector == "semantic:perfect"
        assert message.objects(0) == ["chair"] and message.objects(1) == ["toilet"]
        assert wire.decode(DetectionsMessage, wire.encode(message)) == message
        assert [v.detections for v in seen["robot-bare"].message.views] == [[], []]
        service.send_signal(signal.SIGTERM)
        output = (await asyncio.wait_for(service.communicate(), 30))[0].decode()
    finally:
        if service.returncode is None:
            service.kill()
            await service.wait()
        bus.close()
    assert service.returncode == 0, output
    assert "dropped views on lgr/robot-corrupt/views" in output


async def test_the_service_main_on_either_bus_answers_views_and_counts_garbage(mesh, buses):
    """The same `main` the process runs, in-process on Zenoh peers and on the LoopbackBus (no
    socket): valid views get detections, garbage is dropped and counted on the same path."""
    from lgr_common.metrics import Counters
    from lgr_common.service import ServiceContext
    from lgr_perception.service import main as service_main
    from lgr_perception.settings import PerceptionSettings

    settings = mesh.settings("perception", PerceptionSettings, members=("test",), perception_noise="perfect")
    counters = Counters()
    bus = buses.open(settings, service="perception", counters=counters)
    ctx = ServiceContext(name="perception", settings=settings, bus=bus, counters=counters, stop=asyncio.Event())
    await service_main(ctx)
    client = buses.open(mesh.settings("test"))
    try:
        detections = client.subscribe(keys.detections(), DetectionsMessage, latest=False)
        good = views_message(SCENE, episode_id="contract", viewpoint=1, robot_id="robot-ok", headings=(0.0, 90.0))
        async with asyncio.timeout(30):
            while True:  # Zenoh peers need a moment to connect; the loopback answers the first
                client.publish_bytes(keys.views("robot-garbage"), b"\x00garbage")
                client.publish(keys.views("robot-ok"), good)
                try:
                    received = await asyncio.wait_for(detections.get(), 1.0)
                    break
                except TimeoutError:
                    continue
        assert received.key == keys.detections("robot-ok")
        assert received.message.objects(0) == ["chair"] and received.message.objects(1) == ["toilet"]
        assert counters.get("bus_invalid", key_expr=keys.views()) >= 1
    finally:
        client.close()
        await ctx._close()
        bus.close()
