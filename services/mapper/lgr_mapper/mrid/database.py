"""`Mrid`: the site memories behind one interface, persisted through a `lgr_common.store.Store`
(Redis under `lgr:mrid:` with `LGR_REDIS_URL`, an in-process dictionary without). The mapper
service and the in-process evaluation both drive this class; the HTTP routes and the Zenoh
queryables are thin adapters over its four calls:

    await mrid.observe(site, views, detections, time, target=, score_map=)   # every viewpoint
    await mrid.recall(RecallQuery) -> RecallResult
    await mrid.absent(AbsenceReport) -> RecallResult
    await mrid.qom(QomQuery) -> Qom

Each site is one record (`site/{site}`: its items and, per type, the last LGR layer), loaded
the first time the site is named and written back after every change. The process keeps the
loaded record and is the site's only writer: two mapper processes writing one site would
overwrite each other's changes (one mapper per deployment, as today; README, known gaps). A
store that fails is counted (`mrid_store_failures`) and the memory goes on in this process.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass

import numpy as np

from lgr_common import wire
from lgr_common.geometry import GridFrame
from lgr_common.errors import ContractError
from lgr_common.messages import (
    AbsenceReport,
    DetectionsMessage,
    EncodedArray,
    GridInfo,
    Message,
    Qom,
    QomQuery,
    RecallQuery,
    RecallResult,
    RememberedObject,
    ViewsMessage,
)
from lgr_common.messages.base import Model
from lgr_common.metrics import Counters
from lgr_common.store import Store, StoreUnavailable

from lgr_mapper.mrid.memory import MridConfig, SiteMemory, canonical_label, observation_of
from lgr_mapper.mrid.qom import LgrLayer, pool, qom

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class QomConfig:
    resolution_m: float = 0.25
    radius_m: float = 0.5
    """Cells within an item's extent plus this take its confidence."""
    lgr_weight: float = 0.5
    """The LGR layer is scaled to at most this (memory's evidence outranks a ranking)."""


class LgrRecord(Model):
    grid_info: GridInfo
    values: EncodedArray


class SiteRecord(Message):
    """What the store holds of one site."""

    site: str
    next_id: int = 0
    objects: list[RememberedObject]
    lgr: dict[str, LgrRecord] = {}


class Mrid:
    def __init__(self, store: Store, config: MridConfig | None = None, qom_config: QomConfig | None = None,
                 counters: Counters | None = None, ttl_s: float | None = None) -> None:
        self.store, self.config = store, config or MridConfig()
        self.qom_config = qom_config or QomConfig()
        self.counters = counters or Counters()
        self.ttl_s = ttl_s
        self._sites: dict[str, SiteMemory] = {}
        self._lgr: dict[str, dict[str, LgrLayer]] = {}
        self._locks: dict[str, asyncio.Lock] = {}

    # -- the four calls ---------------------------------------------------------------------------
    async def observe(self, site: str, views: ViewsMessage, detections: DetectionsMessage | None, time: float,
                      target: str | None = None, score_map: tuple[GridFrame, np.ndarray] | None = None) -> None:
        """One viewpoint of a robot working in `site`: sightings, negative observations, and
        (with the episode's target) the fused score map as that type's LGR layer."""
        async with self._lock(site):
            memory = await self._load(site)
            pose = views.pose
            # Depth is decoded only when some item is near enough for a negative observation.
            reach = self.config.negative_range_m
            obs = observation_of(views, detections, time, self.config.min_score,
                                 decode=memory.near(pose.x, pose.z, reach))
            update = memory.observe(obs)
            for name in ("added", "strengthened", "weakened", "removed"):
                if getattr(update, name):
                    self.counters.inc(f"mrid_items_{name}", len(getattr(update, name)))
            if target is not None and score_map is not None:
                frame, values = score_map
                self._lgr.setdefault(site, {})[canonical_label(target)] = pool(frame, values, self.qom_config.resolution_m)
            await self._save(site)

    async def observe_viewpoint(self, core, views: ViewsMessage, detections: DetectionsMessage | None,
                                time: float) -> None:
        """What the mapper runs after `process_viewpoint` of a core (a `MapperCore`) whose
        episode names a site: the viewpoint, with the episode's fused score map as the target's
        LGR layer. Nothing without a site."""
        if core.site is None:
            return
        frame = core.occupancy.frame
        score_map = (frame, core.score_map.fused()) if frame is not None and core.target is not None else None
        await self.observe(core.site, views, detections, time, target=core.target, score_map=score_map)

    async def recall(self, query: RecallQuery) -> RecallResult:
        async with self._lock(query.site):
            memory = await self._load(query.site)
            objects = memory.recall(query.type, query.min_confidence)
            self.counters.inc("mrid_recalls", hit=bool(objects))
            return RecallResult(site=query.site, type=canonical_label(query.type), objects=objects,
                                confident=memory.is_confident(objects))

    async def absent(self, report: AbsenceReport) -> RecallResult:
        async with self._lock(report.site):
            memory = await self._load(report.site)
            removed = memory.report_absent(report.object_id, report.robot_id, report.episode_id, report.viewpoint)
            self.counters.inc("mrid_absences", removed=removed)
            await self._save(report.site)
            objects = memory.recall(report.type)
            return RecallResult(site=report.site, type=canonical_label(report.type), objects=objects,
                                confident=memory.is_confident(objects))

    async def qom(self, query: QomQuery) -> Qom:
        async with self._lock(query.site):
            memory = await self._load(query.site)
            label = canonical_label(query.type)
            c = self.qom_config
            made = qom(memory.recall(label), self._lgr.get(query.site, {}).get(label), c.resolution_m, c.radius_m,
                       c.lgr_weight)
        if made is None:
            return Qom(site=query.site, type=label,
                       grid_info=GridInfo(origin_x=0, origin_z=0, resolution_m=c.resolution_m, rows=0, cols=0))
        frame, values, sources = made
        return Qom(site=query.site, type=label, grid_info=frame.info(), values=EncodedArray.from_numpy(values),
                   sources=sources)

    # -- persistence ------------------------------------------------------------------------------
    def _lock(self, site: str) -> asyncio.Lock:
        return self._locks.setdefault(site, asyncio.Lock())

    @staticmethod
    def _key(site: str) -> str:
        return f"site/{site}"

    async def _load(self, site: str) -> SiteMemory:
        memory = self._sites.get(site)
        if memory is not None:
            return memory
        record = None
        try:
            data = await self.store.get(self._key(site))
            if data is not None:
                record = wire.decode(SiteRecord, data)
        except StoreUnavailable as exc:
            self.counters.inc("mrid_store_failures", op="load")
            log.warning("MRID: could not load site %s: %s", site, exc)
        except ContractError as exc:
            self.counters.inc("mrid_store_failures", op="decode")
            log.warning("MRID: the stored record of site %s is unreadable, starting empty: %s", site, exc)
        if record is None:
            memory = SiteMemory(site, self.config)
        else:
            memory = SiteMemory(site, self.config, record.objects, record.next_id)
            self._lgr[site] = {label: LgrLayer(GridFrame.from_info(r.grid_info), r.values.to_numpy().copy())
                               for label, r in record.lgr.items()}
            log.info("MRID: loaded site %s (%d items)", site, len(memory))
        self._sites[site] = memory
        return memory

    async def _save(self, site: str) -> None:
        memory = self._sites[site]
        record = SiteRecord(site=site, next_id=memory.next_id, objects=memory.objects(),
                            lgr={label: LgrRecord(grid_info=layer.frame.info(), values=EncodedArray.from_numpy(layer.values))
                                 for label, layer in self._lgr.get(site, {}).items()})
        try:
            await self.store.set(self._key(site), wire.encode(record), ttl_s=self.ttl_s)
        except StoreUnavailable as exc:
            self.counters.inc("mrid_store_failures", op="save")
            log.warning("MRID: could not save site %s: %s", site, exc)

    def forget_cache(self) -> None:
        """Drop what this process holds (the next call reloads from the store)."""
        self._sites.clear()
        self._lgr.clear()
