"""`Mrid`: the site memories behind one interface, persisted through a `lgr_common.store.Store`
(Redis under `lgr:mrid:` with `LGR_REDIS_URL`, an in-process dictionary without). The mapper
service and the in-process evaluation both drive this class; the HTTP routes and the Zenoh
queryables are thin adapters over its four calls:

    await mrid.observe(site, views, detections, time, target=, score_map=)   # every viewpoint
    await mrid.recall(RecallQuery) -> RecallResult
    await mrid.absent(AbsenceReport) -> RecallResult
    await mrid.qom(QomQuery) -> Qom
    await mrid.seed(core)                                                      # a site episode's start

Each site is also a map (`map/{site}`, `site_map.py`): the occupancy every episode there mapped,
merged. `seed` starts a new episode's grid from it; `observe_viewpoint` merges the episode's
observed cells back after every viewpoint (idempotent). A stored map that is corrupt, of another
resolution or shape is logged and counted (`mrid_site_map_failures{reason}`), the episode starts
with an empty grid and its merge replaces the bad record.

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
from lgr_mapper.mrid import site_map as sitemap
from lgr_mapper.mrid.site_map import SiteMap, SiteMapError, SiteMapRecord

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
        self._maps: dict[str, SiteMap | None] = {}
        self._map_episodes: dict[str, list[str]] = {}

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
        if self.config.site_map and frame is not None:
            await self.merge_map(core.site, core.episode_id, frame, core.occupancy.logodds, core.occupancy.observed)

    # -- the site map -----------------------------------------------------------------------------
    async def seed(self, core) -> int:
        """Start a site episode's grid (a fresh `MapperCore` with a site) from the site's map;
        returns the known cells it started with (0: no map, the map off, or it was unusable:
        counted, the episode starts with an empty grid)."""
        if not self.config.site_map or core.site is None:
            return 0
        async with self._lock(core.site):
            site = await self._load_map(core.site, core.config.resolution_m)
        if site is None:
            self.counters.inc("mrid_site_map_seeds", found=False)
            return 0
        try:
            core.seed_map(site.frame, site.logodds)
        except ContractError as exc:
            self.counters.inc("mrid_site_map_failures", reason="shape")
            log.warning("MRID: the map of site %s does not fit episode %s, starting empty: %s", core.site,
                        core.episode_id, exc)
            return 0
        self.counters.inc("mrid_site_map_seeds", found=True)
        log.info("MRID: episode %s starts from the map of site %s (%d known cells)", core.episode_id, core.site,
                 core.seeded_cells)
        return core.seeded_cells

    async def site_map(self, site: str, resolution_m: float) -> SiteMap | None:
        async with self._lock(site):
            return await self._load_map(site, resolution_m)

    async def merge_map(self, site: str, episode_id: str, frame: GridFrame, logodds: np.ndarray,
                        observed: np.ndarray) -> None:
        """Write an episode's observed cells over the site's map and store it (size-bounded:
        a map beyond `site_map_max_cells` is not stored, counted `reason=size`)."""
        async with self._lock(site):
            current = await self._load_map(site, frame.resolution)
            try:
                merged = sitemap.merge(current, frame, logodds, observed)
            except SiteMapError as exc:
                self.counters.inc("mrid_site_map_failures", reason="shape")
                log.warning("MRID: episode %s's grid does not merge into the map of site %s, replacing it: %s",
                            episode_id, site, exc)
                merged = sitemap.merge(None, frame, logodds, observed)
            if merged is None:
                return
            episodes = self._map_episodes.setdefault(site, [])
            if not episodes or episodes[-1] != episode_id:
                episodes.append(episode_id)
                del episodes[:-32]
            try:
                record = sitemap.encode(site, merged, episodes, self.config.site_map_max_cells)
            except SiteMapError as exc:
                self.counters.inc("mrid_site_map_failures", reason="size")
                log.warning("MRID: the map of site %s is not stored: %s", site, exc)
                return
            self._maps[site] = merged
            try:
                await self.store.set(self._map_key(site), wire.encode(record), ttl_s=self.ttl_s)
                self.counters.inc("mrid_site_map_merges")
            except StoreUnavailable as exc:
                self.counters.inc("mrid_store_failures", op="save_map")
                log.warning("MRID: could not save the map of site %s: %s", site, exc)

    @staticmethod
    def _map_key(site: str) -> str:
        return f"map/{site}"

    async def _load_map(self, site: str, resolution_m: float) -> SiteMap | None:
        if site in self._maps:
            return self._maps[site]
        site_map = None
        try:
            data = await self.store.get(self._map_key(site))
            if data is not None:
                record = wire.decode(SiteMapRecord, data)
                site_map = sitemap.decode(record, resolution_m, self.config.site_map_max_cells)
                self._map_episodes[site] = list(record.episodes)
        except StoreUnavailable as exc:
            self.counters.inc("mrid_store_failures", op="load_map")
            log.warning("MRID: could not load the map of site %s: %s", site, exc)
            return None  # not cached: the next episode asks the store again
        except ContractError as exc:
            self.counters.inc("mrid_site_map_failures", reason="decode")
            log.warning("MRID: the stored map of site %s is unreadable, starting empty: %s", site, exc)
        except SiteMapError as exc:
            self.counters.inc("mrid_site_map_failures", reason="shape")
            log.warning("MRID: the stored map of site %s cannot be used, starting empty: %s", site, exc)
        self._maps[site] = site_map
        return site_map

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
        self._maps.clear()
        self._map_episodes.clear()
