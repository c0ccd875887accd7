"""The room-knowledge ceiling (issue 32 §2): the best any room-level knowledge could do.

Each candidate is labelled with the true rooms it *leads into*, and scored with how often a room
of that type holds the target in the **tuning** houses:

- a frontier leads into the rooms of the unknown cells next to it (within `LEAD_CELLS` cells of
  its cells, in the mapper's own map): a frontier at a door opens onto the room behind it, one
  behind a sofa onto the room it stands in. A room counts for a frontier when it holds at least
  `MIN_SHARE` of those unknown cells (a stray cell behind a wall corner does not);
- a view candidate (`v{i}`, heading h) leads into the rooms of the frontiers the mapper counts in
  its sector (a frontier whose representative's bearing is within h ± sector/2: the rule of
  `RankCandidate.frontier_cells`); a frontier-list candidate (`f{id}`) into its own;
- a room's value is P(target | room type) (`RoomPrior`, from the ground truth of the houses of
  `TUNING_SETS` only, never a report house), except that a room already *searched* — at least
  `SEARCHED_FRACTION` of its navigable floor known in the mapper's map — that holds no instance
  of the target is worth 0 (negative evidence, perfectly read);
- a candidate is worth the best value of the rooms it leads into (0 with none), its `knowledge`
  those values normalised; candidates are ranked by that value, then by the frontier cells in their sector (the `frontier` bound's
  order, what the robot would explore anyway), then in candidate order.

`room-searched` is the same with every room type worth 1: the ceiling's negative evidence alone,
no knowledge of what room types hold (what it gains over `frontier` is not knowledge but
perfectly read coverage). So `room-ceiling` knows which room is behind each door and what such
rooms hold on average, never where the target stands: it bounds room knowledge, as `oracle` bounds object knowledge. `room-in-view`
(the old `room-oracle`) is another thing: the embedding ranker told which room each view *shows*,
which at a start pose is mostly the room the robot stands in.
"""

from __future__ import annotations

import functools
import json
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from lgr_common.geometry import GridFrame
from lgr_common.messages import CellState
from lgr_common.messages.ranking import RankRequest

from lgr_eval.bounds.rankers import FRONTIER_PREFIX, VIEW_PREFIX, angle_gap, bearing_deg

LEAD_CELLS = 3
"""How far (cells of the mapper's map, 0.05 m: 15 cm) beyond a frontier's cells the unknown
cells it opens onto are looked for."""
MIN_SHARE = 0.2
"""A room counts for a frontier when it holds at least this share of the unknown cells next to it."""
SEARCHED_FRACTION = 0.8
"""A room is searched when this share of its navigable floor is known (free or occupied) in the
mapper's map."""
ROOM_STRIDE = 2
"""Every ROOM_STRIDE-th navigable ground-truth cell (each way) stands for a room's floor."""

Labeller = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""World (x, z) arrays -> the id of the room holding each point ("" for none)."""


# -- P(target | room type) from the tuning houses -----------------------------------------------
@dataclass(frozen=True)
class RoomPrior:
    """P(a room holds an instance of the type | its room type), counted over rooms."""

    holds: dict[str, dict[str, float]]
    """room type -> object type -> fraction of the rooms of that type holding one or more."""
    rooms: dict[str, int]
    """room type -> rooms counted."""
    overall: dict[str, float]
    """object type -> fraction of all rooms holding one: the value of a room type the houses
    never had (a hallway, where no tuning house drew one)."""
    houses: tuple[str, ...]
    """The house ids it was counted on."""

    def p(self, object_type: str, room_type: str) -> float:
        if room_type in self.holds:
            return self.holds[room_type].get(object_type, 0.0)
        return self.overall.get(object_type, 0.0)


def room_prior(houses: Iterable) -> RoomPrior:
    """Count `RoomPrior` over parsed houses (`lgr_simulator.house.House`: rooms, objects with
    their room)."""
    rooms: Counter[str] = Counter()
    holding: dict[str, Counter[str]] = {}
    overall: Counter[str] = Counter()
    total, ids = 0, []
    for house in houses:
        ids.append(house.house_id)
        types_in: dict[str, set[str]] = {r.id: set() for r in house.rooms}
        for obj in house.objects:
            if obj.room_id in types_in:
                types_in[obj.room_id].add(obj.object_type)
        for room in house.rooms:
            rooms[room.room_type] += 1
            total += 1
            holding.setdefault(room.room_type, Counter()).update(types_in[room.id])
            overall.update(types_in[room.id])
    return RoomPrior({t: {o: n / rooms[t] for o, n in c.items()} for t, c in holding.items()}, dict(rooms),
                     {o: n / total for o, n in overall.items()} if total else {}, tuple(ids))


@functools.lru_cache(maxsize=1)
def tuning_prior() -> RoomPrior:
    """`RoomPrior` of every house of the tuning sets (`episodes/sets.TUNING_SETS`): the real and
    committed files, and the generated seeds made in memory (deterministic, no file written).
    Computed once per process (about a second)."""
    from lgr_simulator.generator import generate_house
    from lgr_simulator.house import parse_house, read_house_json

    from lgr_eval.episodes.sets import HOUSES_DIR, SETS, TUNING_SETS, generated_id

    houses = []
    for name in TUNING_SETS:
        chosen = SETS[name]
        for house_id in (*chosen.real, *chosen.committed):
            path = HOUSES_DIR / f"{house_id}.json"
            houses.append(parse_house(read_house_json(path), path.stem, str(path)))
        for seed in chosen.generated:
            houses.append(parse_house(json.loads(generate_house(seed)), generated_id(seed)))
    return room_prior(houses)


# -- labels --------------------------------------------------------------------------------------
def room_labeller(rooms: list[tuple[str, np.ndarray]], inside: Callable) -> Labeller:
    """A vectorised room lookup over (room id, floor polygon); the first room wins on a shared
    edge. `inside(x, z, polygon)`: the points-in-polygon test."""

    def label(x: np.ndarray, z: np.ndarray) -> np.ndarray:
        out = np.full(np.shape(x), "", dtype=object)
        for room_id, polygon in rooms:
            hit = inside(x, z, polygon) & (out == "")
            out[hit] = room_id
        return out

    return label


def leads_into(cells: np.ndarray, states: np.ndarray, frame: GridFrame, label: Labeller,
               reach: int = LEAD_CELLS, min_share: float = MIN_SHARE) -> dict[str, int]:
    """The rooms a frontier opens onto: {room id: unknown cells of it within `reach` cells of the
    frontier's (K, 2) (row, col) cells}, those holding at least `min_share` of them."""
    if len(cells) == 0:
        return {}
    rows, cols = states.shape
    offsets = np.arange(-reach, reach + 1)
    dr, dc = np.meshgrid(offsets, offsets, indexing="ij")
    near = (cells[:, None, :] + np.stack([dr.ravel(), dc.ravel()], axis=1)[None, :, :]).reshape(-1, 2)
    near = near[(near[:, 0] >= 0) & (near[:, 0] < rows) & (near[:, 1] >= 0) & (near[:, 1] < cols)]
    near = np.unique(near, axis=0)
    near = near[states[near[:, 0], near[:, 1]] == CellState.UNKNOWN]
    if len(near) == 0:
        return {}
    x, z = frame.to_world(near[:, 0], near[:, 1])
    counts = Counter(r for r in label(np.asarray(x), np.asarray(z)).tolist() if r)
    seen = sum(counts.values())
    return {room: n for room, n in counts.items() if n >= min_share * seen}


def room_floors(navigable: np.ndarray, truth_frame: GridFrame, label: Labeller,
                stride: int = ROOM_STRIDE) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{room id: world (x, z) of a sample of its navigable ground-truth cells} (what `searched`
    checks; computed once per house)."""
    cells = np.argwhere(navigable)
    cells = cells[(cells[:, 0] % stride == 0) & (cells[:, 1] % stride == 0)]
    x, z = truth_frame.to_world(cells[:, 0], cells[:, 1])
    x, z = np.asarray(x), np.asarray(z)
    labels = label(x, z)
    return {room: (x[labels == room], z[labels == room]) for room in dict.fromkeys(labels.tolist()) if room}


def searched(floors: dict[str, tuple[np.ndarray, np.ndarray]], states: np.ndarray, frame: GridFrame,
             fraction: float = SEARCHED_FRACTION) -> set[str]:
    """The rooms with at least `fraction` of their floor sample known in the mapper's map."""
    out = set()
    for room, (x, z) in floors.items():
        if len(x) == 0:
            continue
        row, col = frame.to_cell(x, z)
        inside = (row >= 0) & (row < frame.rows) & (col >= 0) & (col < frame.cols)
        known = np.zeros(len(x), dtype=bool)
        known[inside] = states[row[inside], col[inside]] != CellState.UNKNOWN
        if known.mean() >= fraction:
            out.add(room)
    return out


def room_values(prior: RoomPrior | None, target_type: str, room_types: dict[str, str], searched_rooms: set[str],
                holding: set[str]) -> dict[str, float]:
    """{room id: its value}: P(target | its type), 0 for a searched room that holds no instance;
    `prior` None (the `room-searched` bound): every other room 1, whatever its type."""
    def value(room_type: str) -> float:
        return 1.0 if prior is None else prior.p(target_type, room_type)

    return {room: 0.0 if room in searched_rooms and room not in holding else value(room_type)
            for room, room_type in room_types.items()}


@dataclass(frozen=True)
class FrontierRooms:
    candidate_id: str
    """`f{id}`, the frontier's candidate id in a frontier-list request."""
    representative_xz: tuple[float, float]
    cells: int
    rooms: dict[str, int]
    """`leads_into` of the frontier."""


def candidate_rooms(request: RankRequest, viewpoint_xz: tuple[float, float], frontiers: list[FrontierRooms],
                    sector_deg: float) -> dict[str, set[str]]:
    """{candidate id: the rooms it leads into}: a view, those of the frontiers in its sector; a
    frontier-list candidate, its own."""
    by_id = {f.candidate_id: f for f in frontiers}
    bearings = [(bearing_deg(viewpoint_xz, f.representative_xz), f) for f in frontiers]
    out: dict[str, set[str]] = {}
    for candidate in request.candidates:
        if candidate.id.startswith(FRONTIER_PREFIX):
            frontier = by_id.get(candidate.id)
            out[candidate.id] = set(frontier.rooms) if frontier else set()
        elif candidate.id.startswith(VIEW_PREFIX):
            heading = candidate.heading_deg if candidate.heading_deg is not None else 0.0
            out[candidate.id] = {room for b, f in bearings if angle_gap(heading, b) <= sector_deg / 2
                                 for room in f.rooms}
    return out


def candidate_values(request: RankRequest, rooms_of: dict[str, set[str]], values: dict[str, float]) -> list[float]:
    """Each candidate's value (candidate order): the best of the rooms it leads into, 0 with none;
    proportionally, the ceiling's `knowledge`."""
    return [max((values.get(r, 0.0) for r in rooms_of.get(c.id, ())), default=0.0) for c in request.candidates]


def ceiling_order(request: RankRequest, rooms_of: dict[str, set[str]], values: dict[str, float]) -> list[int]:
    """The ceiling's permutation: best room value first, then most frontier cells, then candidate order."""
    value = candidate_values(request, rooms_of, values)
    return sorted(range(len(request.candidates)),
                  key=lambda i: (-value[i], -(request.candidates[i].frontier_cells or 0), i))


def view_labels(rooms_of: dict[str, set[str]], room_types: dict[str, str]) -> dict[str, str]:
    """{candidate id: the room types it leads into, joined} (for a response's `rooms`)."""
    return {cid: "+".join(sorted({room_types.get(r, "") for r in rooms})) for cid, rooms in rooms_of.items()}

