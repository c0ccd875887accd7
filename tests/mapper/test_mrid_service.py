"""MRID in the mapper service over real Zenoh (loopback peers): an episode whose target feedback
names a site feeds that site's memory, a second robot recalls what the first saw, reports it
absent, and gets the QOM; an episode without a site feeds nothing."""

from __future__ import annotations

import asyncio
import contextlib

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.messages import AbsenceReport, CellState, FrontierFeedback, MapState, Qom, QomQuery, RecallQuery, RecallResult
from lgr_common.metrics import Counters
from lgr_common.settings import LgrSettings
from lgr_common.store import MemoryStore
from mapper_fake_ranker import FakeRanker
from mapper_scenes import detections_message, room, views_message
from test_mapper_service import connected, next_map

from lgr_mapper.mrid import Mrid
from lgr_mapper.ranker_client import RankerClient
from lgr_mapper.service import MapperService
from lgr_mapper.settings import MapperSettings

SCENE = room(6.0, 4.0, door=(2.5, 3.5))
TOILET_AT = (4.2, 0.4, 2.0)


@contextlib.asynccontextmanager
async def running(mesh, fake: FakeRanker):
    settings = mesh.settings("mapper", MapperSettings, members=("test",), ranker_url=fake.url)
    counters = Counters()
    service_bus = Bus.open(settings, counters=counters)
    client = RankerClient(settings.ranker_url, timeout_s=2.0)
    mrid = Mrid(MemoryStore(), settings.mrid_config(), counters=counters)
    service = MapperService(settings, settings.mapper_config(), service_bus, counters, None, client.rank, mrid=mrid)
    service.start()
    test_bus = Bus.open(mesh.settings("test", LgrSettings))
    try:
        await connected(test_bus)
        yield test_bus, mrid
    finally:
        await service.close()
        await client.aclose()
        test_bus.close()
        service_bus.close()


async def viewpoint(bus: Bus, maps, robot: str, episode: str, site: str | None) -> MapState:
    await bus.query(keys.mapper("feedback", robot), FrontierFeedback(episode_id=episode, target="toilet", site=site),
                    MapState, timeout_s=5.0)
    views = views_message(SCENE, 2.0, 2.0, robot_id=robot, episode_id=episode, viewpoint=0)
    bus.publish(keys.detections(robot), detections_message(views, {2: [("toilet", TOILET_AT)]}))
    bus.publish(keys.views(robot), views)
    return await next_map(maps)


async def test_one_robot_records_another_recalls_over_zenoh(mesh):
    with FakeRanker() as fake:
        async with running(mesh, fake) as (bus, mrid):
            maps = bus.subscribe(keys.map_state(), MapState, latest=False)
            await viewpoint(bus, maps, "robot0", "e1", site=None)  # no site: no memory
            await viewpoint(bus, maps, "robot1", "e2", site="house-a")
            for _ in range(50):  # the memory is fed after the map is published
                recall = await bus.query(keys.mapper("recall", "robot2"), RecallQuery(site="house-a", type="toilet"),
                                         RecallResult, timeout_s=5.0)
                if recall.objects:
                    break
                await asyncio.sleep(0.05)
            [item] = recall.objects
            assert recall.confident and item.views[0].robot_id == "robot1" and item.position[0] == TOILET_AT[0]
            assert (await mrid.recall(RecallQuery(site="house-b", type="toilet"))).objects == []
            qom = await bus.query(keys.mapper("qom", "robot2"), QomQuery(site="house-a", type="toilet"), Qom, 5.0)
            assert qom.values is not None and qom.sources["memory"] > 0
            after = await bus.query(keys.mapper("absent", "robot2"), AbsenceReport(
                site="house-a", type="toilet", object_id=item.id, robot_id="robot2", episode_id="e3", viewpoint=0),
                RecallResult, timeout_s=5.0)
            assert after.objects == []  # seen once, reported absent: removed


async def test_a_site_episode_starts_from_the_map_another_robot_made_over_zenoh(mesh):
    with FakeRanker() as fake:
        async with running(mesh, fake) as (bus, mrid):
            maps = bus.subscribe(keys.map_state(), MapState, latest=False)
            await viewpoint(bus, maps, "robot1", "e1", site="house-a")
            for _ in range(50):  # the site map is merged after the map is published
                if await mrid.site_map("house-a", 0.05) is not None:
                    break
                await asyncio.sleep(0.05)
            start = await bus.query(keys.mapper("feedback", "robot2"),
                                    FrontierFeedback(episode_id="e2", target="sofa", site="house-a"), MapState,
                                    timeout_s=5.0)
            free = int((start.grid.to_numpy() == CellState.FREE).sum())
            assert start.viewpoint == 0 and free > 1000  # known before robot2's first viewpoint
            assert start.viewpoints == 0  # ...and so the navigator waits for that viewpoint's map
            alone = await bus.query(keys.mapper("feedback", "robot3"),
                                    FrontierFeedback(episode_id="e3", target="sofa"), MapState, timeout_s=5.0)
            assert alone.grid_info.rows == 0  # no site: an empty grid, as ever
