"""A mapper process killed and restarted with a real redis-server resumes its episode with the
same grid and scores, and goes on exactly as a mapper that never stopped."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

import pytest
import redis

from lgr_common import keys, wire
from lgr_common.bus import Bus
from lgr_common.errors import QueryTimeout, RemoteError
from lgr_common.messages import FrontierFeedback, MapState, SnapshotQuery
from lgr_common.settings import LgrSettings
from mapper_fake_ranker import FakeRanker
from mapper_scenes import detections_message, room, views_message

from lgr_mapper import snapshot
from lgr_mapper.config import MapperConfig
from lgr_mapper.core import MapperCore, process_viewpoint
from lgr_mapper.ranker_client import RankerClient

SCENE = room(6.0, 4.0, door=(2.5, 3.5))
SNAPSHOT_KEY = "lgr:mapper:robot/robot0"


def _viewpoint(vp: int, x: float, z: float):
    views = views_message(SCENE, x, z, viewpoint=vp)
    return views, detections_message(views, {1: [("toilet", (3.0, 0.4, 5.5))]})


def _start(env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lgr_mapper"], env={**os.environ, **env},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


async def _ask_snapshot(bus: Bus, timeout_s: float = 20.0) -> MapState:
    """The robot's map, once the (re)started mapper answers."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while True:
        try:
            return await bus.query(keys.mapper("snapshot", "robot0"), SnapshotQuery(episode_id="e1"), MapState,
                                   timeout_s=0.5)
        except (QueryTimeout, RemoteError):
            if asyncio.get_running_loop().time() > deadline:
                raise
            await asyncio.sleep(0.1)


async def _publish_viewpoint(bus: Bus, maps, vp: int, x: float, z: float) -> MapState:
    views, detections = _viewpoint(vp, x, z)
    bus.publish(keys.views("robot0"), views)
    bus.publish(keys.detections("robot0"), detections)
    return (await asyncio.wait_for(maps.get(), 20)).message


@pytest.mark.slow
async def test_a_killed_mapper_resumes_from_redis_with_the_same_grid_and_scores(mesh, redis_server):
    redis.Redis.from_url(redis_server).delete(SNAPSHOT_KEY)
    with FakeRanker() as fake:
        test_bus = Bus.open(mesh.settings("test", LgrSettings, members=("mapper", "mapper2")))
        env = {"LGR_REDIS_URL": redis_server, "LGR_RANKER_URL": fake.url, "LGR_LOG_LEVEL": "WARNING"}
        first = _start({**env, **mesh.env("mapper")})
        second = None
        try:
            maps = test_bus.subscribe(keys.map_state("robot0"), MapState, latest=False)
            # The navigator's first word of the episode: its target (also proves the link is up).
            for _ in range(200):
                try:
                    await test_bus.query(keys.mapper("feedback", "robot0"),
                                         FrontierFeedback(episode_id="e1", target="toilet"), MapState, timeout_s=0.5)
                    break
                except QueryTimeout:
                    await asyncio.sleep(0.1)
            else:
                raise AssertionError(f"the mapper never answered: {first.stderr.read1().decode()[-2000:]}")
            await asyncio.sleep(0.3)
            before = await _publish_viewpoint(test_bus, maps, 0, 3.0, 2.0)
            client = redis.Redis.from_url(redis_server)
            # The snapshot of viewpoint 0 is written right after its map is published; one written
            # earlier (on the target feedback, no viewpoint yet) is not the one to resume from.
            for _ in range(200):
                data = client.get(SNAPSHOT_KEY)
                if data is not None and wire.decode(snapshot.CoreSnapshot, data).viewpoints >= 1:
                    break
                await asyncio.sleep(0.05)
            first.send_signal(signal.SIGKILL)
            first.wait(timeout=10)

            second = _start({**env, **mesh.env("mapper2")})
            resumed = await _ask_snapshot(test_bus, timeout_s=30)
            assert resumed.viewpoint == 0 and resumed.ranker_calls == before.ranker_calls
            assert resumed.grid.to_numpy().tobytes() == before.grid.to_numpy().tobytes()
            assert resumed.score_map.to_numpy().tobytes() == before.score_map.to_numpy().tobytes()
            assert [(f.id, f.score) for f in resumed.frontiers] == [(f.id, f.score) for f in before.frontiers]
            await asyncio.sleep(0.3)
            after = await _publish_viewpoint(test_bus, maps, 1, 1.0, 3.2)
        finally:
            for process in (first, second):
                if process is not None and process.poll() is None:
                    process.terminate()
                    process.wait(timeout=10)
            test_bus.close()

        # The same two viewpoints through one core that never stopped give the same map.
        client = RankerClient(fake.url)
        core = MapperCore(MapperConfig(), "robot0", "e1", target="toilet")
        for vp, (x, z) in enumerate([(3.0, 2.0), (1.0, 3.2)]):
            expected = await process_viewpoint(core, *_viewpoint(vp, x, z), client.rank)
        await client.aclose()
    assert after.viewpoint == 1 and after.ranker_calls > before.ranker_calls
    assert wire.encode(after) == wire.encode(expected)
