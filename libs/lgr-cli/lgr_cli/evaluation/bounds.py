"""Evaluation-only rankers that bound what the ranking is worth (issue 13): they plug in where the
ranker does (`process_viewpoint`'s `rank`), so `lgr` and `lgr-fused` run unchanged on top of them.

- `oracle`: ranks by ground truth. A view candidate (`v{i}`, heading h) is worth the geodesic
  distance from the viewpoint to the nearest target instance whose bearing lies in the view's
  sector (h ± sector/2); views with no instance in their sector (or only unreachable ones) come
  last, ordered by how far their heading is from the bearing of the geodesically nearest
  instance. A frontier-list candidate (`f{id}`) is worth the geodesic distance from the
  frontier's representative cell to the target's success region.
- `shuffled`: a seeded random permutation per request (no knowledge at all).

They read the simulator's ground truth, so they live here and nowhere a service can import them
(`tests/cli/test_eval_bounds.py` checks that no service package imports `lgr_cli`).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lgr_common.messages.ranking import RankRequest, RankResponse, ParseInfo, reciprocal_rank

RANKERS = ("service", "oracle", "shuffled")
"""`service`: the real ranker (lgr_ranker, the configured backend)."""

VIEW_PREFIX, FRONTIER_PREFIX = "v", "f"


def respond(request: RankRequest, order: list[int], backend: str) -> RankResponse:
    """A RankResponse for a permutation of the request's candidates (best first)."""
    ranking = [request.candidates[i].id for i in order]
    return RankResponse(
        ranking=ranking, scores={cid: reciprocal_rank(r, request.rrf_k) for r, cid in enumerate(ranking, start=1)},
        rooms={c.id: "" for c in request.candidates}, backend=backend,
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


def shuffled_order(request: RankRequest, seed: int, episode_id: str, viewpoint: int) -> list[int]:
    """A random permutation seeded by the episode, the viewpoint and the request's content."""
    rng = np.random.default_rng([seed, zlib.crc32(episode_id.encode()), viewpoint,
                                 zlib.crc32((request.request_id or "").encode())])
    return [int(i) for i in rng.permutation(len(request.candidates))]
