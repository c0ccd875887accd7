"""MRID persisted: a site's memory written through a real redis-server is what a new process
(a restarted mapper, another host) reads back, QOM's LGR layer included; without Redis the same
class runs over the in-memory store; an unreadable record starts the site empty, counted."""

from __future__ import annotations

import uuid

import numpy as np
import pytest

from lgr_common.geometry import GridFrame
from lgr_common.messages import AbsenceReport, QomQuery, RecallQuery
from lgr_common.metrics import Counters
from lgr_common.store import MemoryStore, open_store
from mapper_scenes import Box, detections_message, room, views_message

from lgr_mapper.mrid import Mrid

TOILET = Box(2.8, 3.3, 0.0, 0.8, 1.8, 2.3)


class _Core:
    """What `observe_viewpoint` reads of a MapperCore: site, target, occupancy frame, score map."""

    def __init__(self, site: str) -> None:
        self.site, self.target, self.episode_id = site, "toilet", "ep-0"
        frame = GridFrame(0.0, 0.0, 0.05, 80, 120)
        values = np.zeros((80, 120), dtype=np.float32)
        values[:, 60:] = 0.5
        self.occupancy = type("Occupancy", (), {"frame": frame, "logodds": np.zeros((80, 120), np.float32),
                                                "observed": np.zeros((80, 120), bool)})()
        self.score_map = type("ScoreMap", (), {"fused": lambda self: values})()


async def feed(mrid: Mrid, site: str, viewpoint: int, seen: bool = True, robot: str = "robot0") -> None:
    views = views_message(room(6, 4) + ([TOILET] if seen else []), 1.0, 2.0, viewpoint=viewpoint, robot_id=robot)
    detections = detections_message(views, {2: [("toilet", (2.8, 0.5, 2.05))]} if seen else {})
    await mrid.observe_viewpoint(_Core(site), views, detections, time=float(viewpoint))


async def test_a_site_written_to_redis_is_read_back_by_another_process(redis_server):
    namespace = f"lgr:mrid-test-{uuid.uuid4().hex[:8]}"
    site = "house-a"
    first = Mrid(open_store(redis_server, namespace))
    await feed(first, site, 0)
    await feed(first, site, 1, robot="robot1")
    before = await first.recall(RecallQuery(site=site, type="toilet"))
    assert before.confident and len(before.objects) == 1 and before.objects[0].seen == 2
    second = Mrid(open_store(redis_server, namespace))  # nothing cached: reads Redis
    after = await second.recall(RecallQuery(site=site, type="Toilet"))
    assert after.objects == before.objects
    qom = await second.qom(QomQuery(site=site, type="toilet"))
    assert qom.values is not None and qom.sources["memory"] > 0 and qom.sources["lgr"] > 0
    # A negative report through the second process reaches the first after a reload: seen twice
    # (evidence 1.8), reported absent (-3): removed.
    answer = await second.absent(AbsenceReport(site=site, type="toilet", object_id=before.objects[0].id,
                                               robot_id="robot1", episode_id="e9", viewpoint=0))
    assert answer.objects == [] and not answer.confident
    assert (await first.recall(RecallQuery(site=site, type="toilet"))).objects == before.objects  # its cache
    first.forget_cache()
    assert (await first.recall(RecallQuery(site=site, type="toilet"))).objects == []
    assert (await first.recall(RecallQuery(site="house-b", type="toilet"))).objects == []  # sites are apart
    await first.store.close()
    await second.store.close()


async def test_in_memory_without_redis_and_unreadable_records_start_empty():
    store = MemoryStore()
    counters = Counters()
    mrid = Mrid(store, counters=counters)
    await feed(mrid, "house-a", 0)
    assert len((await mrid.recall(RecallQuery(site="house-a", type="toilet"))).objects) == 1
    await store.set("site/house-c", b"not a record")
    fresh = Mrid(store, counters=counters)
    assert (await fresh.recall(RecallQuery(site="house-c", type="toilet"))).objects == []
    assert counters.get("mrid_store_failures", op="decode") == 1
    empty = await fresh.qom(QomQuery(site="house-c", type="toilet"))
    assert empty.values is None and empty.grid_info.rows == 0


def test_site_names_are_checked():
    with pytest.raises(ValueError):
        RecallQuery(site="a/b", type="toilet")
