"""`lgr record` / `lgr replay`: the bus into MCAP and back, over real Zenoh peers on loopback,
into a real mapper service (with a real HTTP ranker stand-in)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import subprocess
import sys

from mcap.reader import make_reader

from lgr_cli.observe.bag import Recorder, count_messages, read_bag, replay, schema_name
from lgr_common import keys, wire
from lgr_common.bus import Bus
from lgr_common.errors import QueryTimeout, RemoteError
from lgr_common.messages import FrontierFeedback, Health, MapState, PoseMessage, RobotPose, SnapshotQuery, ViewsMessage
from lgr_common.metrics import Counters
from lgr_common.settings import LgrSettings
from lgr_mapper.ranker_client import RankerClient
from lgr_mapper.service import MapperService
from lgr_mapper.settings import MapperSettings

from tests.conftest import REPO
from tests.mapper.mapper_fake_ranker import FakeRanker
from tests.mapper.mapper_scenes import detections_message, room, views_message

SCENE = room(6.0, 4.0, door=(2.5, 3.5))
ROBOT, EPISODE = "robot0", "e1"
PATH = [(2.0, 1.5), (3.0, 2.0), (4.0, 2.5)]
EPISODE_KEYS = [keys.views(), keys.pose(), keys.detections()]


@contextlib.asynccontextmanager
async def mapper(mesh, name: str, fake: FakeRanker, driver: Bus):
    settings = mesh.settings(name, MapperSettings, ranker_url=fake.url, mapper_detections_timeout_s=5.0)
    counters = Counters()
    bus = Bus.open(settings, counters=counters)
    client = RankerClient(settings.ranker_url, timeout_s=2.0)
    service = MapperService(settings, settings.mapper_config(), bus, counters, None, client.rank)
    service.start()
    try:
        for _ in range(200):  # until it answers (its subscriptions are declared by then)
            try:
                await driver.query(keys.mapper("snapshot", "probe"), SnapshotQuery(), MapState, timeout_s=0.2)
            except RemoteError:
                break
            except QueryTimeout:
                await asyncio.sleep(0.05)
        await asyncio.sleep(0.3)
        yield service
    finally:
        await service.close()
        await client.aclose()
        bus.close()


async def start_episode(driver: Bus) -> None:
    """What the navigator does first: the target, in a feedback query (not on the recording)."""
    await driver.query(keys.mapper("feedback", ROBOT), FrontierFeedback(episode_id=EPISODE, target="toilet"),
                       MapState, timeout_s=5.0)


async def next_map(subscription, viewpoint: int) -> MapState:
    while True:
        received = await asyncio.wait_for(subscription.get(), 15)
        if received.message.viewpoint == viewpoint and received.message.episode_id == EPISODE:
            return received.message


async def drive(driver: Bus, maps) -> list[MapState]:
    """One short episode: views, detections, then the pose after each move."""
    out = []
    for viewpoint, (x, z) in enumerate(PATH):
        views = views_message(SCENE, x, z, robot_id=ROBOT, episode_id=EPISODE, viewpoint=viewpoint)
        driver.publish(keys.views(ROBOT), views)
        driver.publish(keys.detections(ROBOT), detections_message(views, {1: [("toilet", (3.0, 0.4, 3.5))]}))
        out.append(await next_map(maps, viewpoint))
        nx, nz = PATH[min(viewpoint + 1, len(PATH) - 1)]
        driver.publish(keys.pose(ROBOT), PoseMessage(robot_id=ROBOT, episode_id=EPISODE, pose=RobotPose(x=nx, z=nz),
                                                     time_s=float(viewpoint + 1)))
    return out


async def until(predicate, timeout: float = 10.0) -> None:
    deadline = asyncio.get_running_loop().time() + timeout
    while not predicate():
        assert asyncio.get_running_loop().time() < deadline, "condition not met in time"
        await asyncio.sleep(0.05)


async def test_a_recorded_episode_replayed_into_a_fresh_mapper_rebuilds_the_same_map(mesh, tmp_path):
    bag = tmp_path / "episode.mcap"
    driver = Bus.open(mesh.settings("driver", members=("recorder", "mapper-a", "mapper-b")))
    recorder_bus = Bus.open(mesh.settings("recorder"))
    maps = driver.subscribe(keys.map_state(ROBOT), MapState, latest=False)
    try:
        with FakeRanker() as fake:
            recorder = Recorder(recorder_bus.session, bag)
            probe = Health(service="probe", robot_id="probe", version="0", pid=1, host="h", status="ok",
                           started_at=0.0, time=0.0, interval_s=1.0)
            for _ in range(100):  # until the recorder hears the driver
                driver.publish(keys.health("probe", "probe"), probe)
                await asyncio.sleep(0.1)
                if recorder.bag.counts[keys.health("probe", "probe")]:
                    break
            assert recorder.bag.counts[keys.health("probe", "probe")], recorder.counters.snapshot()
            async with mapper(mesh, "mapper-a", fake, driver):
                await start_episode(driver)
                recorded = await drive(driver, maps)
                await until(lambda: recorder.bag.counts[keys.map_state(ROBOT)] == len(PATH))
            counts = recorder.close()
            assert recorder.counters.get("tap_dropped") == 0

            on_file = count_messages(bag)
            assert on_file == dict(counts)
            assert {k: on_file[k] for k in (keys.views(ROBOT), keys.detections(ROBOT), keys.pose(ROBOT),
                                            keys.map_state(ROBOT))} == {
                "lgr/robot0/views": 3, "lgr/robot0/detections": 3, "lgr/robot0/pose": 3, "lgr/robot0/map": 3}
            # What was recorded is what was published, to the byte.
            from_file = [r.message for r in read_bag(bag, [keys.map_state()])]
            assert [wire.encode(m) for m in from_file] == [wire.encode(m) for m in recorded]

            async with mapper(mesh, "mapper-b", fake, driver):  # a fresh mapper, never saw the episode
                await start_episode(driver)
                published = await replay(driver, bag, rate=None, key_exprs=EPISODE_KEYS)
                assert published == {"lgr/robot0/views": 3, "lgr/robot0/detections": 3, "lgr/robot0/pose": 3}
                rebuilt = [await next_map(maps, vp) for vp in range(len(PATH))]
    finally:
        driver.close()
        recorder_bus.close()
    assert recorded[-1].frontiers and recorded[-1].objects and recorded[-1].score_map is not None
    for old, new in zip(recorded, rebuilt):
        assert wire.encode(new) == wire.encode(old)  # grid, score map, frontiers, objects, ranking: all of it


def test_the_file_names_every_schema_for_foxglove(tmp_path):
    from lgr_cli.observe.bag import BagWriter

    path = tmp_path / "named.mcap"
    writer = BagWriter(path)
    views = views_message(SCENE, 2.0, 1.5, robot_id=ROBOT, episode_id=EPISODE, viewpoint=0)
    writer.write(keys.views(ROBOT), views)
    writer.write(keys.pose(ROBOT), PoseMessage(robot_id=ROBOT, episode_id=EPISODE, pose=RobotPose(x=1, z=2), time_s=4.5))
    writer.close()
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "lgr"
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {"lgr_common.messages.ViewsMessage.v1", "lgr_common.messages.PoseMessage.v1"}
        assert schema_name(ViewsMessage) in schemas and all(s.encoding == "jsonschema" for s in schemas.values())
        assert json.loads(schemas["lgr_common.messages.PoseMessage.v1"].data)["title"] == "PoseMessage"
        channels = {c.topic: c for c in summary.channels.values()}
        assert channels["lgr/robot0/views"].message_encoding == "json"
        assert channels["lgr/robot0/views"].metadata == {"lgr_model": "ViewsMessage", "lgr_version": "1"}
        (_, _, pose), = reader.iter_messages(topics=["lgr/robot0/pose"])
        assert pose.publish_time == 4_500_000_000 and json.loads(pose.data)["pose"]["z"] == 2
    back = [r.message for r in read_bag(path)]
    assert wire.encode(back[0]) == wire.encode(views)  # images survive base64 and back


async def test_lgr_replay_publishes_a_recording_from_the_command_line(mesh, tmp_path):
    from lgr_cli.observe.bag import BagWriter

    path = tmp_path / "poses.mcap"
    writer = BagWriter(path)
    for i in range(5):
        writer.write(keys.pose(ROBOT), PoseMessage(robot_id=ROBOT, episode_id=EPISODE, pose=RobotPose(x=i, z=0)),
                     log_time_ns=1_000_000_000 + i * 10_000_000)
    writer.close()
    listener = Bus.open(mesh.settings("listener", members=("replay",)))
    poses = listener.subscribe(keys.pose(), PoseMessage, latest=False)
    env = {**os.environ, **mesh.env("replay"), "PYTHONPATH": str(REPO)}
    process = subprocess.run([sys.executable, "-m", "lgr_cli", "replay", str(path), "--rate", "2",
                              "--connect-wait", "2"], env=env, capture_output=True, text=True, timeout=60)
    try:
        assert process.returncode == 0, process.stderr
        assert "5 messages on 1 keys" in process.stderr
        got = [(await asyncio.wait_for(poses.get(), 5)).message.pose.x for _ in range(5)]
    finally:
        listener.close()
    assert got == [0, 1, 2, 3, 4]
    bad = subprocess.run([sys.executable, "-m", "lgr_cli", "replay", str(tmp_path / "none.mcap")], env=env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "no such file" in bad.stderr


def test_a_contact_sheet_per_viewpoint_from_a_recording(tmp_path):
    import numpy as np
    from PIL import Image

    from lgr_cli.observe.bag import BagWriter
    from lgr_cli.observe.contact_sheet import BEST, CAPTION_H, HEADER_H, main
    from lgr_common.messages import ViewpointRanking

    views = views_message(SCENE, 2.0, 1.5, robot_id=ROBOT, episode_id=EPISODE, viewpoint=0)
    detections = detections_message(views, {5: [("toilet", (3.0, 0.4, 3.5))]})
    ranking = ViewpointRanking(viewpoint=0, position=(2.0, 1.5), headings_deg=[45.0 * i for i in range(8)],
                               ranking=[5, 0, 1, 2, 3, 4, 6, 7], scores=[1 / 2, 1 / 3, 1 / 4, 1 / 5, 1 / 6, 1.0, 1 / 7, 1 / 8],
                               rooms=["bathroom"] * 8)
    from tests.navigator.navigator_world import map_state, room as grid_room

    state = map_state(grid_room(), RobotPose(x=2.0, z=1.5), ranking=ranking, episode_id=EPISODE)
    path = tmp_path / "rec.mcap"
    writer = BagWriter(path)
    for key, message in ((keys.views(ROBOT), views), (keys.detections(ROBOT), detections), (keys.map_state(ROBOT), state)):
        writer.write(key, message)
    writer.close()
    assert main([str(path), "--out", str(tmp_path / "sheets")]) == 0
    (sheet,) = sorted((tmp_path / "sheets").glob("*.png"))
    assert sheet.name == "robot0-e1-vp000.png"
    image = np.asarray(Image.open(sheet).convert("RGB"))
    assert image.shape == (HEADER_H + 2 * (240 + CAPTION_H), 4 * 320, 3)
    best = image[HEADER_H + 240 + CAPTION_H:, 320:640]  # view 5: second row, second column, framed in green
    assert (best[1:3, 1:300] == BEST).all()
    assert not (image[HEADER_H:HEADER_H + 3, 0:300] == BEST).all()  # view 0 is not framed


def test_another_mcap_implementation_reads_the_file(tmp_path):
    """Rerun's MCAP importer (the Rust `mcap` crate, not the Python package that wrote it) sees the
    profile, every channel with its named schema and the message counts."""
    import pytest

    chunk = pytest.importorskip("rerun.chunk", reason="rerun-sdk is not installed (lgr-cli[rerun])")
    from lgr_cli.observe.bag import BagWriter

    path = tmp_path / "other.mcap"
    writer = BagWriter(path)
    for i in range(3):
        writer.write(keys.pose(ROBOT), PoseMessage(robot_id=ROBOT, episode_id=EPISODE, pose=RobotPose(x=i, z=0)))
    writer.write(keys.views(ROBOT), views_message(SCENE, 2.0, 1.5, robot_id=ROBOT, episode_id=EPISODE, viewpoint=0))
    writer.close()
    info = chunk.McapReader(path).info()
    assert (info.profile, info.message_count, info.statistics_present) == ("lgr", 4, True)
    channels = {c.topic: c for c in info.channels}
    assert {t: (c.schema.name, c.schema.encoding, c.message_encoding, c.message_count) for t, c in channels.items()} == {
        "lgr/robot0/pose": ("lgr_common.messages.PoseMessage.v1", "jsonschema", "json", 3),
        "lgr/robot0/views": ("lgr_common.messages.ViewsMessage.v1", "jsonschema", "json", 1)}
