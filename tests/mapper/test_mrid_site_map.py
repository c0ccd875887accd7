"""MRID's site map: merging episodes' grids, the size-bounded encoding and its checks, seeding a
new episode's core (the prior gives way to live observations cell by cell, frontiers only at the
edge of what the site never saw), and the store round trip over a real redis-server with the
empty-grid fallback for a corrupt or mismatched record."""

from __future__ import annotations

import uuid

import numpy as np
import pytest

from lgr_common import wire
from lgr_common.errors import ContractError
from lgr_common.geometry import GridFrame
from lgr_common.messages import CellState, EncodedArray, FrontierFeedback
from lgr_common.metrics import Counters
from lgr_common.store import MemoryStore, open_store
from mapper_scenes import Box, intrinsics, room, views_message

from lgr_mapper import snapshot
from lgr_mapper.config import MapperConfig
from lgr_mapper.core import MapperCore
from lgr_mapper.mrid import Mrid, MridConfig
from lgr_mapper.mrid.site_map import SiteMap, SiteMapError, SiteMapRecord, decode, encode, merge

RES = 0.05
# Two rooms side by side, a door between them (x = 4 wall with a gap at z 1.5..2.5).
WALLS = room(8.0, 4.0) + [Box(4.0, 4.1, 0.0, 2.6, 0.0, 1.5), Box(4.0, 4.1, 0.0, 2.6, 2.5, 4.0)]
CHAIR = Box(1.0, 1.5, 0.0, 0.9, 2.8, 3.3)


def _core(episode: str, site: str | None = "house-a") -> MapperCore:
    core = MapperCore(MapperConfig(), "robot0", episode, target="toilet")
    core.feedback(FrontierFeedback(episode_id=episode, target="toilet", site=site))
    return core


def _state_at(core: MapperCore, x: float, z: float) -> CellState:
    return CellState(int(core.occupancy.states()[core.occupancy.frame.to_cell(x, z)]))


def _occupied_in(core: MapperCore, box: Box) -> int:
    """Occupied cells within the box's footprint."""
    frame = core.occupancy.frame
    (r0, c0), (r1, c1) = frame.to_cell(box.x0, box.z0), frame.to_cell(box.x1, box.z1)
    return int((core.occupancy.states()[r0:r1 + 1, c0:c1 + 1] == CellState.OCCUPIED).sum())


SMALL = intrinsics(160, 120, 45.0)


def _views(scene, x: float, z: float, episode: str, viewpoint: int = 0):
    return views_message(scene, x, z, episode_id=episode, viewpoint=viewpoint, intr=SMALL)


def _mapped(episode: str, x: float, z: float, scene=WALLS, viewpoint: int = 0) -> MapperCore:
    core = _core(episode)
    core.integrate(_views(scene, x, z, episode, viewpoint), None)
    return core


# -- pure: merge, encode, decode ---------------------------------------------------------------------
def test_an_episode_overwrites_the_cells_it_observed_and_keeps_the_others():
    site = SiteMap(GridFrame(0.0, 0.0, RES, 10, 10), np.full((10, 10), 2.0, np.float32))
    frame = GridFrame(0.25, 0.25, RES, 10, 10)  # overlaps the site's lower right quarter, grows it
    logodds = np.full((10, 10), -1.0, np.float32)
    observed = np.zeros((10, 10), bool)
    observed[:2, :2] = True
    out = merge(site, frame, logodds, observed)
    assert (out.frame.rows, out.frame.cols) == (10, 10)  # the observed cells lie inside the site's grid
    assert out.logodds[5, 5] == -1.0 and out.logodds[6, 6] == -1.0 and out.logodds[7, 7] == 2.0
    assert out.logodds[0, 0] == 2.0
    observed[9, 9] = True  # outside the site's grid: it grows
    grown = merge(site, frame, logodds, observed)
    assert (grown.frame.rows, grown.frame.cols) == (15, 15) and grown.logodds[14, 14] == -1.0
    assert merge(None, frame, logodds, np.zeros_like(observed)) is None


def test_the_encoding_round_trips_crops_and_keeps_every_observed_cell():
    logodds = np.zeros((40, 60), np.float32)
    logodds[10:20, 5:25] = -0.4
    logodds[12, 7] = 3.5
    logodds[15, 9] = 0.01  # rounds to 0 in the int8 steps: must stay observed
    record = encode("house-a", SiteMap(GridFrame(-1.0, 2.0, RES, 40, 60), logodds), ["e1"])
    assert (record.grid_info.rows, record.grid_info.cols) == (10, 20)  # cropped to the known cells
    back = decode(wire.decode(type(record), wire.encode(record)), RES)
    assert back.frame.origin_x == pytest.approx(-1.0 + 5 * RES) and back.frame.origin_z == pytest.approx(2.0 + 10 * RES)
    assert back.known_cells == np.count_nonzero(logodds)
    assert back.logodds[2, 2] == pytest.approx(3.5) and back.logodds[0, 0] == pytest.approx(-0.4)
    with pytest.raises(SiteMapError, match="exceeds"):
        encode("house-a", SiteMap(GridFrame(0, 0, RES, 40, 60), logodds), [], max_cells=100)


def test_a_stored_map_of_another_resolution_shape_or_dtype_or_corrupt_is_refused():
    good = encode("s", SiteMap(GridFrame(0, 0, RES, 4, 4), np.full((4, 4), 1.0, np.float32)), [])
    with pytest.raises(SiteMapError, match="resolution|0.1 m"):
        decode(good, 0.1)
    info = good.grid_info.model_copy(update={"rows": 5})
    with pytest.raises(SiteMapError, match="shape"):
        decode(good.model_copy(update={"grid_info": info}), RES)
    floats = EncodedArray.from_numpy(np.ones((4, 4), np.float32))
    with pytest.raises(SiteMapError, match="dtype"):
        decode(good.model_copy(update={"logodds": floats}), RES)
    corrupt = good.logodds.model_copy(update={"data": b"not zlib"})
    with pytest.raises(SiteMapError, match="unreadable"):
        decode(good.model_copy(update={"logodds": corrupt}), RES)
    with pytest.raises(SiteMapError, match="exceeds"):
        decode(good, RES, max_cells=10)


# -- the core seeded with a site map -----------------------------------------------------------------
def test_a_seeded_episode_knows_the_other_room_and_has_fewer_frontiers():
    first = _mapped("e1", 2.0, 2.0)
    first.integrate(_views(WALLS, 6.0, 2.0, "e1", 1), None)
    site = merge(None, first.occupancy.frame, first.occupancy.logodds, first.occupancy.observed)
    fresh = _mapped("e2", 2.0, 2.0)
    seeded = _core("e2")
    seeded.seed_map(site.frame, site.logodds)
    assert seeded.seeded_cells == site.known_cells > 0
    assert _state_at(seeded, 6.0, 0.5) == CellState.FREE  # the far room, before any view
    seeded.integrate(_views(WALLS, 2.0, 2.0, "e2"), None)
    assert _state_at(seeded, 6.0, 0.5) == CellState.FREE and _state_at(fresh, 6.0, 0.5) == CellState.UNKNOWN
    assert len(seeded.frontiers) < len(fresh.frontiers)


def test_live_observations_replace_a_stale_prior_at_once():
    before = _mapped("e1", 2.5, 2.0, scene=WALLS + [CHAIR])
    assert _occupied_in(before, CHAIR) > 0
    site = merge(None, before.occupancy.frame, before.occupancy.logodds, before.occupancy.observed)
    moved = Box(2.8, 3.3, 0.0, 0.9, 0.5, 1.0)  # the chair moved; the robot sees both places again
    after = _core("e2")
    after.seed_map(site.frame, site.logodds)
    assert _occupied_in(after, CHAIR) > 0  # the prior, before looking
    assert _occupied_in(after, moved) == 0
    after.integrate(_views(WALLS + [moved], 2.5, 2.0, "e2"), None)
    assert _occupied_in(after, CHAIR) == 0  # one look, though the prior was sure (log-odds at the top)
    assert _occupied_in(after, moved) > 0


def test_a_prior_of_another_resolution_or_shape_is_a_contract_error_and_changes_nothing():
    core = _core("e1")
    with pytest.raises(ContractError, match="0.1 m"):
        core.seed_map(GridFrame(0, 0, 0.1, 4, 4), np.zeros((4, 4), np.float32))
    with pytest.raises(ContractError, match="cells"):
        core.seed_map(GridFrame(0, 0, RES, 4, 4), np.zeros((3, 4), np.float32))
    assert core.occupancy.frame is None and core.seeded_cells == 0


def test_a_snapshot_keeps_the_seeded_grid_and_what_the_episode_observed():
    site = merge(None, *(lambda c: (c.occupancy.frame, c.occupancy.logodds, c.occupancy.observed))(
        _mapped("e1", 6.0, 2.0)))
    core = _core("e2")
    core.seed_map(site.frame, site.logodds)
    core.integrate(_views(WALLS, 2.0, 2.0, "e2"), None)
    back = snapshot.load(snapshot.dump(core))
    assert np.array_equal(back.occupancy.observed, core.occupancy.observed)
    assert np.array_equal(back.occupancy.logodds, core.occupancy.logodds) and back.seeded_cells == core.seeded_cells


# -- Mrid: the store, the fallback -----------------------------------------------------------------
async def _episode(mrid: Mrid, episode: str, x: float, z: float) -> MapperCore:
    core = _core(episode)
    await mrid.seed(core)
    views = _views(WALLS, x, z, episode)
    core.integrate(views, None)
    await mrid.observe_viewpoint(core, views, None, time=0.0)
    return core


async def test_the_site_map_is_stored_in_redis_and_seeds_an_episode_of_another_process(redis_server):
    namespace = f"lgr:mrid-test-{uuid.uuid4().hex[:8]}"
    first = Mrid(open_store(redis_server, namespace))
    await _episode(first, "e1", 6.0, 2.0)
    counters = Counters()
    second = Mrid(open_store(redis_server, namespace), counters=counters)  # nothing cached: reads Redis
    core = _core("e2")
    assert await second.seed(core) > 0 and _state_at(core, 6.0, 2.0) == CellState.FREE
    assert counters.get("mrid_site_map_seeds", found=True) == 1
    other = _core("e3", site="house-b")
    assert await second.seed(other) == 0 and other.occupancy.frame is None  # another site: empty grid
    off = Mrid(open_store(redis_server, namespace), MridConfig(site_map=False))
    assert await off.seed(_core("e4")) == 0


async def test_a_corrupt_or_mismatched_stored_map_is_counted_and_the_episode_starts_empty():
    store = MemoryStore()
    await store.set("map/house-a", b"garbage")
    counters = Counters()
    mrid = Mrid(store, counters=counters)
    core = await _episode(mrid, "e1", 2.0, 2.0)
    assert core.seeded_cells == 0 and counters.get("mrid_site_map_failures", reason="decode") == 1
    good = wire.decode(SiteMapRecord, await store.get("map/house-a"))  # the merge replaced the bad record
    assert good.episodes == ["e1"]
    coarse = MapperCore(MapperConfig(resolution_m=0.1), "robot0", "e2", target="toilet")
    coarse.feedback(FrontierFeedback(episode_id="e2", target="toilet", site="house-a"))
    fresh = Mrid(store, counters=counters)
    assert await fresh.seed(coarse) == 0 and coarse.occupancy.frame is None
    assert counters.get("mrid_site_map_failures", reason="shape") == 1
