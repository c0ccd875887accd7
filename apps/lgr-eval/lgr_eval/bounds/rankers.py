"""Evaluation-only rankers that bound what the ranking is worth (issue 13): they plug in where the
ranker does (the ranker app the in-process mapper calls serves `inprocess.EvaluationRanker`), so
`lgr` and `lgr-fused` run unchanged on top of them.

- `oracle`: ranks by ground truth. A view candidate (`v{i}`, heading h) is worth the geodesic
  distance from the viewpoint to the nearest target instance whose bearing lies in the view's
  sector (h ± sector/2); views with no instance in their sector (or only unreachable ones) come
  last, ordered by how far their heading is from the bearing of the geodesically nearest
  instance. A frontier-list candidate (`f{id}`) is worth the geodesic distance from the
  frontier's representative cell to the target's success region.
- `shuffled`: a seeded random permutation per request (no knowledge at all; uniform `knowledge`).
- `frontier`: no knowledge, no ground truth: the views by the frontier cells the mapper counts in
  their sector (`RankCandidate.frontier_cells`), most first; what the embedding ranker's
  exploration term would do without the model (the ablation of its knowledge), and every
  candidate the same `knowledge`.
- `room-in-view` (called `room-oracle` before issue 32; the old name still works): the real
  embedding ranker, told the true room type each view *shows* (the room holding most of the
  view's depth hits) in place of its own classification. Not a ceiling of room knowledge: at a
  start pose almost every view shows the room the robot stands in.
- `room-ceiling` (issue 32, `room_ceiling.py`): each view labelled with the true rooms it *leads
  into* (through the frontiers in its sector) and scored with P(target | room type) of the
  tuning houses, searched rooms without the target at zero: the best room-level knowledge can do.
- `room-searched`: the same labels with every room type worth 1: only its negative evidence
  (searched rooms without the target at zero), no knowledge of what rooms hold.

They read the simulator's ground truth, so they live here and nowhere a service can import them
(`tests/eval/test_eval_protocol.py` checks that no service package names `lgr_eval`).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lgr_common.messages.ranking import ParseInfo, RankRequest, RankResponse, rank_distribution, reciprocal_rank

RANKERS = ("service", "oracle", "shuffled", "room-in-view", "room-ceiling", "room-searched", "frontier")
"""`service`: the real ranker (lgr_ranker, the configured backend)."""
RANKER_ALIASES = {"room-oracle": "room-in-view"}
"""Old names that still work (a variant is named by the new one: `lgr-fused@room-oracle` runs,
and is reported, as `lgr-fused@room-in-view`)."""


def ranker_name(name: str) -> str:
    """The ranker a name (or an old alias) means."""
    return RANKER_ALIASES.get(name, name)

VIEW_PREFIX, FRONTIER_PREFIX = "v", "f"


def uniform(request: RankRequest) -> list[float]:
    """The knowledge of a bound that has none: every candidate alike."""
    return [1.0 / len(request.candidates)] * len(request.candidates)


def proportional(values: list[float]) -> list[float]:
    """Non-negative values as a distribution (uniform when they are all zero)."""
    total = sum(values)
    return [v / total for v in values] if total > 0 else [1.0 / len(values)] * len(values)


def respond(request: RankRequest, order: list[int], backend: str,
            knowledge: list[float] | None = None) -> RankResponse:
    """A RankResponse for a permutation of the request's candidates (best first); `knowledge`
    (candidate order) defaults to the ranking's `rank_distribution`."""
    ranking = [request.candidates[i].id for i in order]
    if knowledge is None:
        knowledge = rank_distribution(len(order), order, request.rrf_k)
    return RankResponse(
        ranking=ranking, scores={cid: reciprocal_rank(r, request.rrf_k) for r, cid in enumerate(ranking, start=1)},
        rooms={c.id: "" for c in request.candidates},
        knowledge={c.id: p for c, p in zip(request.candidates, knowledge)}, backend=backend,
        parse=ParseInfo(status="ok", detail=f"{backend} bound"), cached=False, llm_calls=0, latency_ms=0.0,
        request_id=request.request_id)


def angle_gap(a_deg: float, b_deg: float) -> float:
    """Smallest absolute difference of two headings, in [0, 180]."""
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


def bearing_deg(origin: tuple[float, float], point: tuple[float, float]) -> float:
    """The heading convention of views and frontier candidates: 0 along +z, 90 along +x."""
    return math.degrees(math.atan2(point[0] - origin[0], point[1] - origin[1])) % 360.0


@dataclass(frozen=True)
class Target:
    """One instance of the target type: where it is and how far every cell is from it."""

    xz: tuple[float, float]
    distance: Callable[[float, float], float]
    """Geodesic metres from a world point to this instance's success region (inf: unreachable)."""


def view_distances(request: RankRequest, viewpoint_xz: tuple[float, float], targets: list[Target],
                   sector_deg: float) -> dict[str, float | None]:
    """Each view candidate's oracle key: geodesic metres from the viewpoint to the nearest
    reachable target instance whose bearing lies in its sector (None: none there)."""
    here = [(t.distance(*viewpoint_xz), bearing_deg(viewpoint_xz, t.xz)) for t in targets]
    out: dict[str, float | None] = {}
    for candidate in request.candidates:
        if candidate.id.startswith(VIEW_PREFIX):
            heading = candidate.heading_deg if candidate.heading_deg is not None else 0.0
            inside = [d for d, b in here if math.isfinite(d) and angle_gap(heading, b) <= sector_deg / 2]
            out[candidate.id] = min(inside) if inside else None
    return out


def oracle_order(request: RankRequest, viewpoint_xz: tuple[float, float], targets: list[Target],
                 sector_deg: float, frontier_distance: Callable[[str], float]) -> list[int]:
    """The oracle's permutation (module docstring); ties keep candidate order."""
    here = [(t.distance(*viewpoint_xz), bearing_deg(viewpoint_xz, t.xz)) for t in targets]
    reachable = [(d, b) for d, b in here if math.isfinite(d)]
    nearest_bearing = min(reachable)[1] if reachable else None
    keys = []
    for i, candidate in enumerate(request.candidates):
        if candidate.id.startswith(FRONTIER_PREFIX):
            distance = frontier_distance(candidate.id)
            keys.append((0 if math.isfinite(distance) else 1, distance if math.isfinite(distance) else 0.0, i))
            continue
        heading = candidate.heading_deg if candidate.heading_deg is not None else 0.0
        inside = [d for d, b in reachable if angle_gap(heading, b) <= sector_deg / 2]
        if inside:
            keys.append((0, min(inside), i))
        else:
            gap = angle_gap(heading, nearest_bearing) if nearest_bearing is not None else 0.0
            keys.append((1, gap, i))
    return [k[2] for k in sorted(keys)]


def frontier_order(request: RankRequest) -> list[int]:
    """Most frontier cells first; ties (and candidates without a count) keep candidate order."""
    return sorted(range(len(request.candidates)), key=lambda i: (-(request.candidates[i].frontier_cells or 0), i))


def shuffled_order(request: RankRequest, seed: int, episode_id: str, viewpoint: int) -> list[int]:
    """A random permutation seeded by the episode, the viewpoint and the request's content."""
    rng = np.random.default_rng([seed, zlib.crc32(episode_id.encode()), viewpoint,
                                 zlib.crc32((request.request_id or "").encode())])
    return [int(i) for i in rng.permutation(len(request.candidates))]


# -- room-in-view (formerly room-oracle) ---------------------------------------------------------
ROOM_CATEGORY = {"Bathroom": "bathroom", "Bedroom": "bedroom", "Kitchen": "kitchen", "LivingRoom": "living room"}
"""ProcTHOR room types -> the paper's room categories (evaluation only)."""

PULL_BACK_M = 0.15
"""Depth hits lie on walls and furniture faces; each is moved this far back towards the camera
before its room is looked up, so a wall hit counts for the room in front of it."""


def view_room(hits_xz: np.ndarray, camera_xz: tuple[float, float], rooms: list[tuple[str, np.ndarray]],
              inside: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]) -> str | None:
    """The room category holding most of a view's depth hits ((K, 2) world x, z), or None when
    none falls in a room of a known type. `rooms`: (ProcTHOR type, polygon); `inside`: the
    points-in-polygon test."""
    if len(hits_xz) == 0:
        return None
    camera = np.asarray(camera_xz, dtype=np.float64)
    offset = hits_xz - camera
    length = np.linalg.norm(offset, axis=1, keepdims=True)
    points = hits_xz - offset / np.maximum(length, 1e-9) * np.minimum(PULL_BACK_M, length)
    counts: dict[str, int] = {}
    for room_type, polygon in rooms:
        category = ROOM_CATEGORY.get(room_type)
        if category is not None:
            counts[category] = counts.get(category, 0) + int(inside(points[:, 0], points[:, 1], polygon).sum())
    best = max(counts.items(), key=lambda kv: kv[1], default=(None, 0))
    return best[0] if best[1] > 0 else None


def room_in_view_backend(base: type):
    """The real embedding backend (class `base`) with its step 1 (which room a view shows) taken
    from `given` ({candidate id: room category}) where one is given; step 2 (how the target
    relates to that room, and to what the view shows) is the backend's own. Evaluation only: it
    subclasses the backend here rather than adding a hook to the ranker."""

    class RoomOracleBackend(base):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            self.name = f"room-in-view+{self.name}"
            self.given: dict[str, str] = {}
            self._pending = None

        def rank_sync(self, query):
            index = {name.lower(): i for i, name in enumerate(query.room_categories)}
            self._pending = iter([index.get((self.given.get(c.id) or "").lower()) for c in query.candidates])
            try:
                return super().rank_sync(query)
            finally:
                self._pending = None

        # The backend asks room_scores once per candidate, in order, then (for a view with no
        # object) unknown_room_affinity: both answer with the given room when there is one.
        def room_scores(self, objects, rooms):
            scores = super().room_scores(objects, rooms)
            self._current = next(self._pending, None) if self._pending is not None else None
            if self._current is None:
                return scores
            one_hot = np.zeros_like(scores)
            one_hot[self._current] = 1.0
            return one_hot

        def unknown_room_affinity(self, target_room, categories):
            if getattr(self, "_current", None) is not None:
                return float(target_room[self._current])
            return super().unknown_room_affinity(target_room, categories)

    return RoomOracleBackend


room_oracle_backend = room_in_view_backend
"""The old name (before issue 32)."""
