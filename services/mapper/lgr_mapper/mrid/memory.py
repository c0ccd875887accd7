"""MRID's per-site object memory, pure: viewpoints in, items out (no I/O, no clock).

Every viewpoint of every robot in a site is one *observation*: the detections it made (label and
world position) and the 8 cameras it looked through (pose, intrinsics, metric depth). The rules,
one function each, applied once per viewpoint and item (so the 8 views of one turn count once,
as in the occupancy grid):

- **seen** (`match_sightings`): a detection joins the nearest item of its label within
  `merge_m` (horizontal), else it starts a new item. A matched item is *strengthened*: its
  evidence (log-odds that it is still there) goes up by `hit` (capped at `max_evidence`), its
  position moves to the running mean of its detections, its extent grows to cover them.
- **looked at and not seen** (`looked_at`): an item that this viewpoint did not detect, whose
  place one of the cameras saw — the item's point projects inside the image, no farther than
  `negative_range_m`, and the depth there reaches it (nothing in front) — is *weakened* by `miss`:
  a negative observation. An item outside every view, or hidden behind something, learns
  nothing (no evidence either way).
- **reported absent** (`report_absent`): a robot drove to verify a remembered item and did not
  find it; `absent` is added once for that viewpoint (on top of the view-based miss only when
  the views did not count one already).
- **removed** (`prune`): an item whose evidence falls below `remove_below` is forgotten.

`confidence` is sigmoid(evidence); an answer is *confident* when its best item reaches
`confident_at`. With the defaults an item seen once with a clear detection (score 0.9:
evidence 0.9, confidence 0.71) is confident, one with a doubtful one (score 0.6, as the semantic
detector's false positives) is not; one miss removes either; an item seen four times survives
two misses, and one absence report plus one miss removes it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Annotated

import numpy as np

from lgr_common.bounds import Ge, Gt, Le, Lt
from lgr_common.imaging import decode_depth
from lgr_common.messages import (
    DetectionsMessage,
    RememberedObject,
    RememberedView,
    ViewsMessage,
)
from lgr_common.vocabulary import LABELS, label_of


@dataclass(frozen=True)
class MridConfig:
    merge_m: Annotated[float, Gt(0)] = 1.0
    """A detection this close (horizontally) to an item of its label is that item."""
    hit: Annotated[float, Gt(0)] = 1.0
    """Evidence added per viewpoint that detects the item, times the detection's score (the
    best of the viewpoint's)."""
    miss: Annotated[float, Lt(0)] = -1.5
    """Evidence added per viewpoint that looked at its place and did not detect it."""
    absent: Annotated[float, Lt(0)] = -3.0
    """Evidence added when a robot that went to verify it reports it absent."""
    max_evidence: Annotated[float, Gt(0)] = 5.0
    remove_below: float = 0.0
    """Items whose evidence falls below this are removed."""
    confident_at: Annotated[float, Gt(0), Lt(1)] = 0.7
    """A recall is confident (worth a map-based search) when its best item reaches this
    confidence (sigmoid of the evidence)."""
    negative_range_m: Annotated[float, Gt(0)] = 3.0
    """A negative observation needs the item's place this close to the camera: the detector
    misses far objects (semantic detector's recall falls with range), so farther looks say
    nothing."""
    occlusion_margin_m: Annotated[float, Ge(0)] = 0.25
    """The depth at the item's pixel may end this much before the item (plus its extent) and
    still count as seeing its place (its own front face, the depth noise)."""
    min_extent_m: float = 0.25
    min_score: Annotated[float, Ge(0), Le(1)] = 0.0
    """Detections below this score are not remembered."""
    max_views: int = 8
    """Viewpoints kept per item (newest)."""
    site_map: bool = True
    """Keep the site's occupancy map (`site_map.py`): every episode at the site starts from it
    and merges what it mapped into it (False: each episode starts with an empty grid)."""
    site_map_max_cells: Annotated[int, Ge(1)] = 4_000_000
    """Largest site map stored (cells after cropping to the known ones: 100 m x 100 m at 5 cm)."""

    def __post_init__(self) -> None:
        for name in ("merge_m", "hit", "negative_range_m", "max_evidence"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not (self.miss < 0 and self.absent < 0):
            raise ValueError("miss and absent must be < 0 (they weaken an item)")
        if not self.remove_below < self.hit <= self.max_evidence:
            raise ValueError("need remove_below < hit <= max_evidence (a new item must survive its first sighting)")
        if self.site_map_max_cells < 1:
            raise ValueError(f"site_map_max_cells must be >= 1, got {self.site_map_max_cells}")
        if not 0 < self.confident_at < 1 or self.max_views < 1 or self.min_extent_m < 0 or self.occlusion_margin_m < 0:
            raise ValueError("need 0 < confident_at < 1, max_views >= 1, min_extent_m >= 0, occlusion_margin_m >= 0")


def sigmoid(value: float) -> float:
    return 1.0 / (1.0 + math.exp(-value))


def canonical_label(name: str) -> str:
    """The detector's plain-words label of a query that may name a ProcTHOR type ("Toilet")."""
    text = name.strip()
    return label_of(text) if text in LABELS else text.lower()


# -- observations --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Sighting:
    label: str
    position: tuple[float, float, float]
    view: int
    score: float = 1.0


@dataclass(frozen=True)
class Camera:
    """What one view looked through: pose, pinhole, metric depth (NaN = no return)."""

    view: int
    camera_to_world: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    depth: np.ndarray
    depth_max_m: float

    def sees(self, point: tuple[float, float, float], extent_m: float, range_m: float, margin_m: float) -> bool:
        """Whether the place of `point` lies in this view, within `range_m`, unoccluded."""
        rotation, origin = self.camera_to_world[:3, :3], self.camera_to_world[:3, 3]
        x, y, z = rotation.T @ (np.asarray(point, dtype=np.float64) - origin)
        if z <= 0.1 or math.hypot(point[0] - origin[0], point[2] - origin[2]) > range_m:
            return False
        u, v = self.cx + self.fx * x / z, self.cy + self.fy * y / z
        if not (0 <= u < self.width and 0 <= v < self.height):
            return False
        col, row = int(u), int(v)
        window = self.depth[max(row - 2, 0):row + 3, max(col - 2, 0):col + 3]
        finite = window[np.isfinite(window)]
        reached = float(np.median(finite)) if finite.size else self.depth_max_m  # no return: nothing near
        return reached >= z - extent_m - margin_m


@dataclass(frozen=True)
class Observation:
    """One viewpoint of one robot, as MRID sees it."""

    robot_id: str
    episode_id: str
    viewpoint: int
    time: float
    camera_xz: tuple[float, float]
    sightings: tuple[Sighting, ...]
    cameras: tuple[Camera, ...]


def observation_of(views: ViewsMessage, detections: DetectionsMessage | None, time: float,
                   min_score: float = 0.0, decode: bool = True) -> Observation:
    """The observation of a viewpoint (`decode=False` skips the depth images: sightings only, no
    negative observations; used when no item is near enough to need them)."""
    sightings: list[Sighting] = []
    if detections is not None:
        for view in sorted(detections.views, key=lambda v: v.index):
            for d in view.detections:
                if d.position is not None and d.score >= min_score:
                    sightings.append(Sighting(d.label, tuple(float(c) for c in d.position), view.index, d.score))
    cameras = []
    if decode:
        for view in sorted(views.views, key=lambda v: v.index):
            k = view.intrinsics
            cameras.append(Camera(view.index, np.asarray(view.camera_to_world, dtype=np.float64).reshape(4, 4), k.fx,
                                  k.fy, k.cx, k.cy, k.width, k.height, decode_depth(view.depth), k.depth_max_m))
    return Observation(views.robot_id, views.episode_id, views.viewpoint, time, (views.pose.x, views.pose.z),
                       tuple(sightings), tuple(cameras))


# -- the memory -----------------------------------------------------------------------------------
@dataclass
class Item:
    id: int
    label: str
    x: float
    y: float
    z: float
    extent_m: float
    first_seen: float
    last_seen: float
    seen: int = 1
    missed: int = 0
    evidence: float = 0.0
    views: list[RememberedView] = field(default_factory=list)
    last_update: tuple[str, str, int] = ("", "", -1)
    """(robot, episode, viewpoint) of the last change: one update per viewpoint."""

    def public(self) -> RememberedObject:
        return RememberedObject(
            id=self.id, label=self.label, position=(self.x, self.y, self.z), extent_m=self.extent_m,
            first_seen=self.first_seen, last_seen=self.last_seen, seen=self.seen, missed=self.missed,
            evidence=self.evidence, confidence=sigmoid(self.evidence), views=list(self.views))

    @classmethod
    def of(cls, o: RememberedObject) -> Item:
        return cls(o.id, o.label, *o.position, o.extent_m, o.first_seen, o.last_seen, o.seen, o.missed, o.evidence,
                   list(o.views))


@dataclass(frozen=True)
class Update:
    """What one observation changed (item ids)."""

    added: tuple[int, ...] = ()
    strengthened: tuple[int, ...] = ()
    weakened: tuple[int, ...] = ()
    removed: tuple[int, ...] = ()


class SiteMemory:
    """The items of one site (see the module docstring for the rules)."""

    def __init__(self, site: str, config: MridConfig | None = None, items: Iterable[RememberedObject] = (),
                 next_id: int = 0) -> None:
        self.site = site
        self.config = config or MridConfig()
        self.items: dict[int, Item] = {o.id: Item.of(o) for o in items}
        self.next_id = max([next_id, *(i + 1 for i in self.items)])

    def __len__(self) -> int:
        return len(self.items)

    def near(self, x: float, z: float, radius_m: float) -> bool:
        """Whether any item lies within `radius_m` (plus its extent) of (x, z)."""
        return any(math.hypot(i.x - x, i.z - z) <= radius_m + i.extent_m for i in self.items.values())

    # -- rules ------------------------------------------------------------------------------------
    def observe(self, obs: Observation) -> Update:
        """Apply one viewpoint: sightings strengthen or add, looks without sightings weaken. A
        viewpoint already applied to an item (the same robot, episode and viewpoint) changes it
        no more."""
        key = (obs.robot_id, obs.episode_id, obs.viewpoint)
        matched, fresh = self.match_sightings(obs)
        added, strengthened = [], []
        for item_id, sightings in matched.items():
            item = self.items[item_id]
            if item.last_update == key:
                continue
            (added if item_id in fresh else strengthened).append(item_id)
            self._strengthen(item, sightings, obs, key)
        weakened = []
        for item in list(self.items.values()):
            if item.id in matched or item.last_update == key:
                continue
            if self.looked_at(item, obs.cameras):
                self._weaken(item, self.config.miss, key)
                weakened.append(item.id)
        removed = self.prune()
        return Update(tuple(added), tuple(strengthened), tuple(w for w in weakened if w not in removed), removed)

    def match_sightings(self, obs: Observation) -> tuple[dict[int, list[Sighting]], set[int]]:
        """Item id -> the sightings of this viewpoint that belong to it, and the ids of the items
        started by sightings that matched none (later sightings of the viewpoint may join them)."""
        fresh: set[int] = set()
        matched: dict[int, list[Sighting]] = {}
        for s in obs.sightings:
            item = self._nearest(s.label, s.position[0], s.position[2])
            if item is None:
                item = Item(self.next_id, s.label, *s.position, self.config.min_extent_m, obs.time, obs.time, seen=0)
                self.items[item.id] = item
                self.next_id += 1
                fresh.add(item.id)
            matched.setdefault(item.id, []).append(s)
        return matched, fresh

    def looked_at(self, item: Item, cameras: Iterable[Camera]) -> bool:
        c = self.config
        return any(cam.sees((item.x, item.y, item.z), item.extent_m, c.negative_range_m, c.occlusion_margin_m)
                   for cam in cameras)

    def report_absent(self, item_id: int, robot_id: str, episode_id: str, viewpoint: int) -> bool:
        """A robot verified the item's place and did not find it; returns whether the item was
        removed. Unknown ids (already forgotten) change nothing."""
        item = self.items.get(item_id)
        if item is None:
            return True
        key = (robot_id, episode_id, viewpoint)
        # The views of that viewpoint may have counted a miss already: count the report's
        # extra weight only (absent - miss), so one look is never two full negatives.
        self._weaken(item, self.config.absent - (self.config.miss if item.last_update == key else 0.0), key,
                     count=item.last_update != key)
        return item_id in self.prune()

    def prune(self) -> tuple[int, ...]:
        gone = tuple(i for i, item in self.items.items() if item.evidence < self.config.remove_below)
        for i in gone:
            del self.items[i]
        return gone

    def _nearest(self, label: str, x: float, z: float) -> Item | None:
        best, best_d = None, self.config.merge_m
        for item in self.items.values():
            if item.label == label:
                d = math.hypot(item.x - x, item.z - z)
                if d < best_d or (d == best_d and best is not None and item.id < best.id):
                    best, best_d = item, d
        return best

    def _strengthen(self, item: Item, sightings: list[Sighting], obs: Observation, key: tuple[str, str, int]) -> None:
        n = item.seen
        mean = np.mean([s.position for s in sightings], axis=0)
        weight = n / (n + 1) if n > 0 else 0.0  # one viewpoint = one observation of the position
        item.x, item.y, item.z = (float(weight * a + (1 - weight) * b) for a, b in zip((item.x, item.y, item.z), mean))
        spread = max(math.hypot(s.position[0] - item.x, s.position[2] - item.z) for s in sightings)
        item.extent_m = max(item.extent_m, min(spread, self.config.merge_m))
        item.seen = n + 1
        # Weighted by the detector's confidence: a false positive (scored low) needs a second
        # sighting before the memory is confident of it, a clear detection hardly.
        item.evidence = min(self.config.max_evidence, item.evidence + self.config.hit * max(s.score for s in sightings))
        item.last_seen = obs.time
        views = sorted({s.view for s in sightings})
        item.views = (item.views + [RememberedView(robot_id=obs.robot_id, episode_id=obs.episode_id,
                                                   viewpoint=obs.viewpoint, view=views[0], camera_xz=obs.camera_xz)])
        item.views = item.views[-self.config.max_views:]
        item.last_update = key

    def _weaken(self, item: Item, amount: float, key: tuple[str, str, int], count: bool = True) -> None:
        item.evidence += amount
        item.missed += int(count)
        item.last_update = key

    # -- answers ----------------------------------------------------------------------------------
    def recall(self, label: str, min_confidence: float = 0.0) -> list[RememberedObject]:
        """The items of `label`, most confident first (ties: most seen, then id)."""
        wanted = canonical_label(label)
        items = [i for i in self.items.values() if i.label == wanted and sigmoid(i.evidence) >= min_confidence]
        items.sort(key=lambda i: (-i.evidence, -i.seen, i.id))
        return [i.public() for i in items]

    def is_confident(self, objects: list[RememberedObject]) -> bool:
        return bool(objects) and objects[0].confidence >= self.config.confident_at

    def objects(self) -> list[RememberedObject]:
        return [self.items[i].public() for i in sorted(self.items)]

    def copy(self) -> SiteMemory:
        out = SiteMemory(self.site, self.config, (), self.next_id)
        out.items = {i: replace(item, views=list(item.views)) for i, item in self.items.items()}
        return out
