"""Procedural houses in the ProcTHOR schema, built from real statistics (`priors/`).

Which statistic drives which choice:

| choice | statistic |
|---|---|
| how many rooms of each type | a Structured3D house composition (3,500 real homes) of 3 to 8 rooms, drawn by frequency, counting ProcTHOR's four room types (kitchen, living room, bedroom, bathroom) |
| room sizes | ProcTHOR room areas by type (quartiles of 30 generated houses), drawn by inverse CDF |
| layout | a slicing floor plan: the house rectangle cut in proportion to the room areas, rooms listed so each bathroom follows a bedroom (en-suite) |
| doors | a spanning tree of the adjacent rooms grown from the living room (or kitchen), each door drawn with weight = ProcTHOR door counts between the two room types; bathrooms get one door |
| floor objects | per room type: the types ProcTHOR allows there (`room_object_weights`, weight > 0) or that its houses hold; kept with the fraction of ProcTHOR rooms of that type holding the type, else iGibson's fraction of rooms with the matching furniture, else the weight's default (weight 1 also skipped with p = 0.8, ProcTHOR's `P_W1_ASSET_SKIPPED`); counts from the mean count when present; at most ProcTHOR's `max_floor_objects` |
| where they stand | `object_placement_flags`: against a wall (onEdge / inCorner, chosen with p = 0.7, ProcTHOR's `P_CHOOSE_EDGE`) or in the middle; chairs face a table or desk when one stands there; door swing areas stay clear |
| wall objects | paintings and wall fixtures with their ProcTHOR room fractions and counts, 1.3-1.7 m up; TVs on a TV stand when there is one, else on the wall |
| small objects | `receptacle_contents`: each object type on each receptacle with its observed probability |
| sizes | the AI2-THOR asset boxes (`ai2thor_asset_bboxes.csv`): a real asset of the type is drawn and its box used |

The `branching` layout (issue 32: homes where choosing among doors matters) changes the plan and
keeps every other row above:

| choice | statistic |
|---|---|
| how many rooms of each type | a Structured3D composition with at least 2 bedrooms and 2 bathrooms and 6 to 12 rooms, drawn by frequency, counting the four types and `corridor` (a corridor becomes one `Hallway`) |
| the hub | the hallway when the composition has a corridor, else a living room |
| hallway size | one cell of ProcTHOR's floor-plan grid wide, U(1.6, 2.2) m (`interior_boundary_scale`), across the whole house |
| bathrooms | one stays shared and opens onto the hub; the others are en-suites, each opening only onto its bedroom (ProcTHOR's `avoid_doors_from_metarooms`; Bathroom-Bedroom is ProcTHOR's commonest door, 21 of 102) |
| layout | a band across the house holding the hub (a living room flanked by 0 to 2 rooms: whichever plan leaves its most elongated room closest to square), a row of rooms on each side of it, each room as large as drawn; an en-suite lies behind its bedroom, or beside it when the row is too shallow |
| doors | every room touching the hub opens onto it (en-suites excepted); the rest join the spanning tree with ProcTHOR's door counts as weights, never through a bathroom; the hub needs at least 3 doors |
| hallway objects | iGibson's 5 corridors: chair, chest (Dresser), console table (SideTable), dryer, floor lamp, shelf (ShelvingUnit), washer, pictures, each with its fraction of corridors and count |

Every house is checked with the simulator's own ground truth (all rooms reachable by the
robot; for `branching` also every target instance); a layout that fails is drawn again from
(seed, attempt), so a seed always gives the same house, byte for byte.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from lgr_common.vocabulary import NOT_OBJECTS

from lgr_simulator.config import SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house
from lgr_simulator.planar import subtract_intervals
from lgr_simulator.priors import Asset, assets, rows
from lgr_simulator.writer import HouseWriter

ROOM_TYPES = ("LivingRoom", "Kitchen", "Bedroom", "Bathroom")
_S3D_COLUMNS = {"n_living_room": "LivingRoom", "n_kitchen": "Kitchen", "n_bedroom": "Bedroom", "n_bathroom": "Bathroom"}
_IGIBSON_ROOMS = {"living_room": "LivingRoom", "kitchen": "Kitchen", "bedroom": "Bedroom", "bathroom": "Bathroom"}
_IGIBSON_TYPES = {
    "bed": "Bed", "sofa": "Sofa", "chair": "Chair", "sofa_chair": "ArmChair", "coffee_table": "CoffeeTable",
    "floor_lamp": "FloorLamp", "shelf": "ShelvingUnit", "toilet": "Toilet", "sink": "Sink", "fridge": "Fridge",
    "counter": "CounterTop", "picture": "Painting", "plant": "HousePlant", "standing_tv": "Television",
    "trash_can": "GarbageCan", "stool": "Stool", "chest": "Dresser", "washer": "WashingMachine",
    "dryer": "ClothesDryer", "basket": "LaundryHamper", "table": "SideTable",
}
MAX_FLOOR_OBJECTS = ((1, 0.005), (4, 0.01), (5, 0.02), (6, 0.1), (7, 0.865))
"""ProcTHOR's `SamplingVars.max_floor_objects` distribution (procthor/utils/types.py)."""
P_W1_SKIPPED = 0.8
P_CHOOSE_EDGE = 0.7
DEFAULT_PRESENCE = 0.2
MIN_ROOMS = 3
MAX_ROOMS = 8
"""Homes of 3 to 8 rooms: ObjectNav needs rooms to search (Structured3D also lists studios)."""
MIN_ROOM_SIDE_M = 2.0
WALL_HEIGHT_M = 2.7
WALL_GAP_M = 0.04
"""Objects stand this far from a wall's line (walls are 5 cm thick about it)."""
DOOR_CLEARANCE_M = 0.9
MAX_ATTEMPTS = 50
MAX_ON_RECEPTACLE = 6

LAYOUTS = ("default", "branching")
BRANCHING_ROOMS = (6, 12)
"""Homes of 6 to 12 rooms: ProcTHOR's own room specs go up to `12-room` and `12-room-3-bed`."""
HALLWAY_WIDTH_M = (1.6, 2.2)
"""A hallway is one cell of ProcTHOR's floor-plan grid wide: `interior_boundary_scale` is
U(1.6, 2.2) m per cell (procthor/utils/types.py, `SamplingVars.sample`), its narrowest room."""
MIN_HUB_DOORS = 3
BRANCHING_ATTEMPTS = 200
"""Plans drawn per seed before giving up: most fail cheaply (a room too thin, a bathroom off the hub)."""
_IGIBSON_CORRIDOR_TYPES = {**_IGIBSON_TYPES, "console_table": "SideTable"}
"""iGibson corridor furniture as ProcTHOR types; ProcTHOR has no console table, and a side
table is the narrow table against a wall that a console table is."""


@dataclass(frozen=True)
class Rect:
    x0: float
    z0: float
    x1: float
    z1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def depth(self) -> float:
        return self.z1 - self.z0

    @property
    def area(self) -> float:
        return self.width * self.depth

    def overlaps(self, other: Rect, gap: float = 0.0) -> bool:
        return (self.x0 < other.x1 + gap and other.x0 < self.x1 + gap
                and self.z0 < other.z1 + gap and other.z0 < self.z1 + gap)

    def inside(self, other: Rect, margin: float = 0.0) -> bool:
        return (self.x0 >= other.x0 + margin and self.x1 <= other.x1 - margin
                and self.z0 >= other.z0 + margin and self.z1 <= other.z1 - margin)


@dataclass
class _Room:
    id: str
    room_type: str
    rect: Rect
    index: int
    keepout: list[Rect] = field(default_factory=list)
    footprints: list[tuple[Rect, str]] = field(default_factory=list)
    wall_spans: list[tuple[int, float, float]] = field(default_factory=list)
    """(side, start, end) taken on the walls by doors, windows and wall objects."""


@dataclass(frozen=True)
class Priors:
    compositions: tuple[tuple[dict[str, int], float], ...]
    areas: dict[str, tuple[float, ...]]
    doors: dict[frozenset, float]
    presence: dict[tuple[str, str], tuple[float, float, int]]
    """(room type, object type) -> (probability, mean count when present, max count)."""
    floor_types: dict[str, tuple[str, ...]]
    wall_types: dict[str, tuple[str, ...]]
    flags: dict[str, dict[str, bool]]
    receptacles: dict[str, tuple[tuple[str, float], ...]]
    by_type: dict[str, tuple[Asset, ...]]
    branching_compositions: tuple[tuple[dict[str, int], float], ...] = ()
    """The compositions of the `branching` layout, `Hallway` counted (0 or 1)."""


@functools.cache
def priors() -> Priors:
    compositions, branching = [], []
    for row in rows("structured3d_house_compositions.csv"):
        counts = {room: int(row[col]) for col, room in _S3D_COLUMNS.items()}
        if MIN_ROOMS <= sum(counts.values()) <= MAX_ROOMS:
            compositions.append((counts, float(row["n_scenes"])))
        counts = {**counts, "Hallway": min(int(row["n_corridor"]), 1)}
        if not counts["Hallway"] and not counts["LivingRoom"]:
            counts["LivingRoom"] = 1  # the hub
        if (counts["Bedroom"] >= 2 and counts["Bathroom"] >= 2
                and BRANCHING_ROOMS[0] <= sum(counts.values()) <= BRANCHING_ROOMS[1]):
            branching.append((counts, float(row["n_scenes"])))
    areas = {row["room_type"]: tuple(float(row[k]) for k in ("area_min_m2", "area_p25_m2", "area_median_m2",
                                                              "area_p75_m2", "area_max_m2"))
             for row in rows("procthor_sample_houses_room_areas.csv")}
    doors = {frozenset((row["room_type_a"], row["room_type_b"])): float(row["n_doors"])
             for row in rows("procthor_sample_houses_door_adjacency.csv")}
    flags = {row["object_type"]: {k: row[k] == "1" for k in ("onFloor", "onWall", "inCorner", "inMiddle", "onEdge",
                                                              "multiplePerRoom", "isPickupable")}
             for row in rows("object_placement_flags.csv")}
    presence: dict[tuple[str, str], tuple[float, float, int]] = {}
    for row in rows("igibson_room_furniture_summary.csv"):
        room, kind = _IGIBSON_ROOMS.get(row["room_type"]), _IGIBSON_TYPES.get(row["object_category"])
        if room and kind and (room, kind) not in presence:
            presence[(room, kind)] = (float(row["frac_rooms_with_category"]), float(row["mean_count_when_present"]),
                                      int(row["max_count"]))
    for row in rows("procthor_sample_houses_object_counts.csv"):  # ProcTHOR's own houses come first
        presence[(row["room_type"], row["object_type"])] = (
            float(row["frac_rooms_with_object"]), float(row["mean_count_when_present"]), int(row["max_count"]))
    weights = {(row["room_type"], row["object_type"]): int(row["weight"] or 0) for row in rows("room_object_weights.csv")}
    floor_types, wall_types = {}, {}
    for room in ROOM_TYPES:
        allowed = {t for (r, t), w in weights.items() if r == room and w > 0}
        seen = {t for (r, t) in presence if r == room}
        candidates = sorted((allowed | seen) - NOT_OBJECTS - {"Television"})
        floor_types[room] = tuple(t for t in candidates if flags.get(t, {}).get("onFloor")
                                  and not flags[t]["isPickupable"])
        wall_types[room] = tuple(t for t in candidates if flags.get(t, {}).get("onWall"))
        for t in allowed - {p[1] for p in presence if p[0] == room}:
            presence[(room, t)] = (DEFAULT_PRESENCE * (1 - P_W1_SKIPPED if weights[(room, t)] == 1 else 1.0), 1.0, 1)
    hallway = set()
    for row in rows("igibson_room_furniture_summary.csv"):
        kind = _IGIBSON_CORRIDOR_TYPES.get(row["object_category"])
        if row["room_type"] == "corridor" and kind:
            presence[("Hallway", kind)] = (float(row["frac_rooms_with_category"]),
                                           float(row["mean_count_when_present"]), int(row["max_count"]))
            hallway.add(kind)
    candidates = sorted(hallway - NOT_OBJECTS - {"Television"})
    floor_types["Hallway"] = tuple(t for t in candidates if flags.get(t, {}).get("onFloor")
                                   and not flags[t]["isPickupable"])
    wall_types["Hallway"] = tuple(t for t in candidates if flags.get(t, {}).get("onWall"))
    receptacles: dict[str, list[tuple[str, float]]] = {}
    for row in rows("receptacle_contents.csv"):
        receptacles.setdefault(row["receptacle_type"], []).append((row["object_type"], float(row["p"])))
    by_type: dict[str, list[Asset]] = {}
    for asset in sorted(assets().values(), key=lambda a: a.asset_id):
        by_type.setdefault(asset.object_type, []).append(asset)
    return Priors(tuple(compositions), areas, doors, presence, floor_types, wall_types, flags,
                  {k: tuple(v) for k, v in receptacles.items()}, {k: tuple(v) for k, v in by_type.items()},
                  tuple(branching))


def generate(seed: int, layout: str = "default") -> dict[str, Any]:
    """A connected house for a seed (deterministic), as ProcTHOR JSON; `layout` is one of
    LAYOUTS (`default`: 3 to 8 rooms on a slicing plan; `branching`: 6 to 12 rooms round a hub)."""
    if layout not in LAYOUTS:
        raise ValueError(f"unknown layout {layout!r}: one of {', '.join(LAYOUTS)}")
    config = SimulatorConfig()
    branching = layout == "branching"
    for attempt in range(MAX_ATTEMPTS):
        if branching:
            rng = np.random.default_rng([seed, attempt, 1])
            house = _BranchingGenerator(priors(), rng).house(
                {"generator": "lgr-simulator", "layout": layout, "seed": seed, "attempt": attempt})
        else:
            rng = np.random.default_rng([seed, attempt])
            house = _Generator(priors(), rng).house({"generator": "lgr-simulator", "seed": seed, "attempt": attempt})
        if house is None:
            continue
        truth = GroundTruth(parse_house(house, f"generated-{seed}"), config)
        if truth.unreachable_rooms() or not truth.target_types():
            continue
        if branching and truth.unreachable_instances():
            continue
        start = truth.sample_poses(1, seed)[0]
        house["metadata"]["agent"] = {"position": {"x": start.x, "y": 0.95, "z": start.z},
                                      "rotation": {"x": 0, "y": start.yaw_deg, "z": 0}, "horizon": 0, "standing": True}
        return house
    raise RuntimeError(f"no connected {layout} house for seed {seed} in {MAX_ATTEMPTS} attempts")


def generate_house(seed: int, layout: str = "default") -> str:
    """`generate` as the bytes `lgr house generate` writes."""
    import json

    return json.dumps(generate(seed, layout), indent=1) + "\n"


class _Generator:
    def __init__(self, priors: Priors, rng: np.random.Generator) -> None:
        self.p = priors
        self.rng = rng
        self.writer = HouseWriter(wall_height_m=WALL_HEIGHT_M)
        self.counter = 0

    # -- rooms and layout ----------------------------------------------------------------------
    def house(self, metadata: dict[str, Any]) -> dict[str, Any] | None:
        types = self._room_types()
        areas = [self._area(t) for t in types]
        rects = self._layout(areas)
        if rects is None:
            return None
        rooms = [_Room(f"room|{i + 2}", t, r, i + 2) for i, (t, r) in enumerate(zip(types, rects))]
        for room in rooms:
            r = room.rect
            self.writer.add_room(room.id, room.room_type, [(r.x0, r.z0), (r.x0, r.z1), (r.x1, r.z1), (r.x1, r.z0)])
        if not self._doors(rooms):
            return None
        for room in rooms:
            self._windows(room, rooms)
        for room in rooms:
            self._furnish(room)
        metadata = {**metadata, "roomSpecId": "+".join(f"{types.count(t)}-{t}" for t in ROOM_TYPES if t in types)}
        return self.writer.house(metadata)

    def _room_types(self) -> list[str]:
        counts, weights = zip(*self.p.compositions)
        pick = self.rng.choice(len(counts), p=np.array(weights) / sum(weights))
        chosen = counts[int(pick)]
        types = [t for t in ROOM_TYPES for _ in range(chosen[t])]
        if "LivingRoom" not in types and "Kitchen" not in types:
            types.insert(0, "LivingRoom")  # a hub to enter by
        # Each bathroom right after a bedroom, so the slicing plan puts them side by side.
        baths = [t for t in types if t == "Bathroom"]
        others = [t for t in types if t != "Bathroom"]
        out = []
        for t in others:
            out.append(t)
            if t == "Bedroom" and baths:
                out.append(baths.pop())
        return out + baths

    def _area(self, room_type: str) -> float:
        quantiles = self.p.areas[room_type]
        return float(np.interp(self.rng.uniform(), [0, 0.25, 0.5, 0.75, 1.0], quantiles))

    def _layout(self, areas: list[float]) -> list[Rect] | None:
        total = sum(areas)
        aspect = self.rng.uniform(1.0, 1.6)
        width = round(math.sqrt(total * aspect), 2)
        depth = round(total / width, 2)
        rects = _slice(Rect(0.0, 0.0, width, depth), areas)
        if any(min(r.width, r.depth) < MIN_ROOM_SIDE_M for r in rects):
            return None
        return rects

    # -- doors and windows ---------------------------------------------------------------------
    def _doors(self, rooms: list[_Room]) -> bool:
        shared = {}
        for i, a in enumerate(rooms):
            for b in rooms[i + 1:]:
                edge = _shared_edge(a.rect, b.rect)
                if edge is not None and edge[3] - edge[2] >= 1.4:
                    shared[(a.index, b.index)] = edge
        by_index = {r.index: r for r in rooms}
        hub = next((r for t in ("LivingRoom", "Kitchen") for r in rooms if r.room_type == t), rooms[0])
        tree = {hub.index}
        while len(tree) < len(rooms):
            options, weights = [], []
            for (i, j), edge in shared.items():
                if (i in tree) == (j in tree):
                    continue
                inside = by_index[i if i in tree else j]
                if inside.room_type == "Bathroom" and len(rooms) > 2:
                    continue  # a bathroom is entered, never passed through
                options.append((i, j))
                pair = frozenset((by_index[i].room_type, by_index[j].room_type))
                weights.append(self.p.doors.get(pair, 0.0) + 1.0)
            if not options:
                return False
            i, j = options[int(self.rng.choice(len(options), p=np.array(weights) / sum(weights)))]
            self._door(by_index[i], by_index[j], shared[(i, j)])
            tree.update((i, j))
        self._front_door(hub, rooms)
        return True

    def _front_door(self, hub: _Room, rooms: list[_Room]) -> None:
        """An exterior door (closed: the robot stays in) on a wall of the hub no room shares."""
        outer = _exterior_sides(hub, rooms)
        if outer:
            side, lo, hi = outer[int(self.rng.integers(len(outer)))]
            asset = self._asset("Doorway", max_width=hi - lo - 0.4)
            if asset is not None:
                a, b = _span_on(hub.rect, side, lo, hi, asset.size[0], self.rng)
                self.writer.add_door(f"door|1|{hub.index}", asset.asset_id, hub.id, None, a, b, asset.size[1])
                along = (a[0], b[0]) if side in (0, 1) else (a[1], b[1])
                hub.wall_spans.append((side, min(along) - 0.1, max(along) + 0.1))

    def _door(self, a: _Room, b: _Room, edge: tuple[str, float, float, float]) -> None:
        axis, line, lo, hi = edge
        asset = self._asset("Doorway", max_width=min(hi - lo - 0.4, 1.1))
        assert asset is not None  # single doors are 1.0-1.1 m wide and shared edges at least 1.4 m
        width = asset.size[0]
        start = round(_uniform(self.rng, lo + 0.2, hi - 0.2 - width), 3)
        p0, p1 = ((line, start), (line, start + width)) if axis == "x" else ((start, line), (start + width, line))
        self.writer.add_door(f"door|{a.index}|{b.index}", asset.asset_id, a.id, b.id, p0, p1, asset.size[1])
        for room in (a, b):
            room.keepout.append(_door_zone(room.rect, axis, line, start, start + width))
            side = _side_of(room.rect, axis, line)
            room.wall_spans.append((side, start - 0.1, start + width + 0.1))

    def _windows(self, room: _Room, rooms: list[_Room]) -> None:
        sides = [s for s in _exterior_sides(room, rooms) if s[2] - s[1] >= 1.6]
        if not sides or self.rng.uniform() > 0.6:
            return
        side, lo, hi = max(sides, key=lambda s: s[2] - s[1])
        asset = self._asset("Window", max_width=hi - lo - 0.6, max_height=WALL_HEIGHT_M - 1.0)
        if asset is None:
            return
        if any(s == side and not (e <= lo or b >= hi) for s, b, e in room.wall_spans):
            return
        a, b = _span_on(room.rect, side, lo, hi, asset.size[0], self.rng)
        sill = 0.8
        self.writer.add_window(f"window|{room.index}|0", asset.asset_id, room.id, a, b, sill, sill + asset.size[1])
        along = (a[0], b[0]) if side in (0, 1) else (a[1], b[1])
        room.wall_spans.append((side, min(along), max(along)))

    # -- furniture -----------------------------------------------------------------------------
    def _furnish(self, room: _Room) -> None:
        rng, p = self.rng, self.p
        budget = int(rng.choice([n for n, _ in MAX_FLOOR_OBJECTS], p=[w for _, w in MAX_FLOOR_OBJECTS]))
        wanted: list[str] = []
        for object_type in p.floor_types[room.room_type]:
            chance, mean, most = p.presence.get((room.room_type, object_type), (0.0, 1.0, 1))
            if rng.uniform() < chance:
                count = 1
                if p.flags[object_type]["multiplePerRoom"]:
                    count = min(max(1, most), 1 + int(rng.poisson(max(mean - 1.0, 0.0))))
                wanted += [object_type] * count
        # Big things first, as ProcTHOR places its priority types first.
        wanted.sort(key=lambda t: -max(a.size[0] * a.size[2] for a in p.by_type[t]))
        placed: list[dict[str, Any]] = []
        groups = 0
        for object_type in wanted:
            if object_type != "Chair" and groups >= budget:
                continue
            obj = self._place_floor(room, object_type)
            if obj is not None:
                placed.append(obj)
                groups += object_type != "Chair"  # chairs join a table's group
        tv_chance = p.presence.get((room.room_type, "Television"), (0.0, 1.0, 1))[0]
        stand = next((o for o in placed if o["_type"] == "TVStand"), None)
        wants_tv = rng.uniform() < tv_chance
        for obj in placed:
            self._fill_receptacle(obj, tv=wants_tv and obj is stand)
        for obj in placed:
            for key in ("_type", "_top"):
                obj.pop(key)
            self.writer.add_object(obj)
        wall = list(p.wall_types[room.room_type])
        if wants_tv and stand is None:
            wall.append("Television")
        for object_type in wall:
            chance, mean, most = p.presence.get((room.room_type, object_type), (0.0, 1.0, 1))
            if object_type == "Television":
                chance = 1.0
            if rng.uniform() >= chance:
                continue
            count = min(max(1, most), 1 + int(rng.poisson(max(mean - 1.0, 0.0))))
            for _ in range(count):
                obj = self._place_wall(room, object_type)
                if obj is not None:
                    self.writer.add_object(obj)

    def _place_floor(self, room: _Room, object_type: str) -> dict[str, Any] | None:
        flags = self.p.flags[object_type]
        fits = [a for a in self.p.by_type[object_type]
                if max(a.size[0], a.size[2]) < min(room.rect.width, room.rect.depth) - 1.0]
        if not fits:
            return None
        asset = fits[int(self.rng.integers(len(fits)))]
        sx, sy, sz = asset.size
        for _ in range(40):
            if object_type == "Chair" and (table := self._table_spot(room, sz)) is not None:
                x, z, yaw = table
            elif (flags["onEdge"] or flags["inCorner"]) and (not flags["inMiddle"] or self.rng.uniform() < P_CHOOSE_EDGE):
                x, z, yaw = self._edge_spot(room, sx, sz, corner=flags["inCorner"] and not flags["onEdge"])
            else:
                yaw = float(90 * self.rng.integers(4))
                ex, ez = (sx, sz) if yaw in (0.0, 180.0) else (sz, sx)
                r = room.rect
                if r.width - ex < 1.0 or r.depth - ez < 1.0:
                    continue
                x = _uniform(self.rng, r.x0 + 0.5 + ex / 2, r.x1 - 0.5 - ex / 2)
                z = _uniform(self.rng, r.z0 + 0.5 + ez / 2, r.z1 - 0.5 - ez / 2)
            footprint = _footprint(x, z, sx, sz, yaw)
            if not footprint.inside(room.rect, WALL_GAP_M - 1e-9):
                continue
            if any(footprint.overlaps(k) for k in room.keepout) or any(footprint.overlaps(f, 0.02) for f, _ in room.footprints):
                continue
            room.footprints.append((footprint, object_type))
            return self._object(room, asset, x, sy / 2, z, yaw) | {"_type": object_type, "_top": sy}
        return None

    def _edge_spot(self, room: _Room, sx: float, sz: float, corner: bool) -> tuple[float, float, float]:
        r = room.rect
        side = int(self.rng.integers(4))  # 0: z0 wall, 1: z1 wall, 2: x0 wall, 3: x1 wall
        lo, hi = (r.x0, r.x1) if side < 2 else (r.z0, r.z1)
        free_lo, free_hi = lo + WALL_GAP_M + sx / 2, hi - WALL_GAP_M - sx / 2
        along = (free_lo if self.rng.uniform() < 0.5 else free_hi) if corner else _uniform(self.rng, free_lo, free_hi)
        off = WALL_GAP_M + sz / 2
        # The object's front (local +z) faces into the room.
        if side == 0:
            return along, r.z0 + off, 0.0
        if side == 1:
            return along, r.z1 - off, 180.0
        if side == 2:
            return r.x0 + off, along, 90.0
        return r.x1 - off, along, 270.0

    def _table_spot(self, room: _Room, depth: float) -> tuple[float, float, float] | None:
        tables = [f for f, t in room.footprints if t in ("DiningTable", "Desk", "CoffeeTable")]
        if not tables:
            return None
        t = tables[int(self.rng.integers(len(tables)))]
        side = int(self.rng.integers(4))
        gap = depth / 2 + 0.05
        if side == 0:
            return _uniform(self.rng, t.x0 + 0.2, t.x1 - 0.2), t.z0 - gap, 0.0
        if side == 1:
            return _uniform(self.rng, t.x0 + 0.2, t.x1 - 0.2), t.z1 + gap, 180.0
        if side == 2:
            return t.x0 - gap, _uniform(self.rng, t.z0 + 0.2, t.z1 - 0.2), 90.0
        return t.x1 + gap, _uniform(self.rng, t.z0 + 0.2, t.z1 - 0.2), 270.0

    def _place_wall(self, room: _Room, object_type: str) -> dict[str, Any] | None:
        choices = self.p.by_type.get(object_type, ())
        if not choices:
            return None
        asset = choices[int(self.rng.integers(len(choices)))]
        sx, sy, sz = asset.size
        r = room.rect
        for _ in range(20):
            side = int(self.rng.integers(4))
            lo, hi = (r.x0, r.x1) if side < 2 else (r.z0, r.z1)
            if hi - lo < sx + 0.4:
                continue
            along = _uniform(self.rng, lo + 0.2 + sx / 2, hi - 0.2 - sx / 2)
            if any(s == side and along - sx / 2 < e and along + sx / 2 > b for s, b, e in room.wall_spans):
                continue
            room.wall_spans.append((side, along - sx / 2, along + sx / 2))
            y = _uniform(self.rng, 1.3, 1.7) if object_type != "Television" else 1.45
            off = 0.025 + sz / 2 + 0.005
            x, z, yaw = ((along, r.z0 + off, 0.0), (along, r.z1 - off, 180.0),
                         (r.x0 + off, along, 90.0), (r.x1 - off, along, 270.0))[side]
            return self._object(room, asset, x, max(y, 1.05 + sy / 2), z, yaw)
        return None

    def _fill_receptacle(self, receptacle: dict[str, Any], tv: bool) -> None:
        contents = list(self.p.receptacles.get(receptacle["_type"], ()))
        if tv:
            contents.insert(0, ("Television", 1.0))
        top = receptacle["_top"]
        asset = assets()[receptacle["assetId"]]
        sx, _, sz = asset.size
        taken: list[Rect] = []
        for object_type, chance in contents:
            if len(receptacle["children"]) >= MAX_ON_RECEPTACLE or top > 2.0:
                break
            if self.rng.uniform() >= chance or object_type not in self.p.by_type:
                continue
            fits = [a for a in self.p.by_type[object_type] if a.size[0] < sx - 0.05 and a.size[2] < sz - 0.05]
            if not fits:
                continue
            item = fits[int(self.rng.integers(len(fits)))]
            ix, iy, iz = item.size
            for _ in range(10):
                lx = _uniform(self.rng, -(sx - ix) / 2, (sx - ix) / 2) if object_type != "Television" else 0.0
                lz = _uniform(self.rng, -(sz - iz) / 2, (sz - iz) / 2) if object_type != "Television" else 0.0
                spot = Rect(lx - ix / 2, lz - iz / 2, lx + ix / 2, lz + iz / 2)
                if any(spot.overlaps(t) for t in taken):
                    continue
                taken.append(spot)
                yaw = receptacle["rotation"]["y"]
                h = math.radians(yaw)
                cx, cz = receptacle["position"]["x"], receptacle["position"]["z"]
                # Local (lx, lz) of the receptacle's frame into the world (Unity yaw).
                x = cx + lx * math.cos(h) + lz * math.sin(h)
                z = cz - lx * math.sin(h) + lz * math.cos(h)
                child = self._object(None, item, x, top + iy / 2, z, yaw, small=True)
                receptacle["children"].append(child)
                break

    def _object(self, room: _Room | None, asset: Asset, x: float, y: float, z: float, yaw: float,
                small: bool = False) -> dict[str, Any]:
        self.counter += 1
        prefix = "small" if small else (str(room.index) if room else "0")
        return {"id": f"{prefix}|{self.counter}", "assetId": asset.asset_id,
                "position": {"x": round(x, 4), "y": round(y, 4), "z": round(z, 4)},
                "rotation": {"x": 0, "y": yaw, "z": 0}, "kinematic": not small, "children": []}

    def _asset(self, object_type: str, max_width: float, max_height: float = 10.0) -> Asset | None:
        fits = [a for a in self.p.by_type[object_type] if a.size[0] <= max_width and a.size[1] <= max_height
                and "Double" not in a.asset_id]
        return fits[int(self.rng.integers(len(fits)))] if fits else None


@dataclass(frozen=True)
class _Unit:
    """Rooms placed together: one room, or a bedroom and its en-suite bathroom."""

    types: tuple[str, ...]
    areas: tuple[float, ...]

    @property
    def area(self) -> float:
        return sum(self.areas)


class _BranchingGenerator(_Generator):
    """Rooms round a hub (a hallway, or a living room) so that most ways pass a choice of doors:
    a band across the house holds the hub, a row of rooms lies on each side of the band."""

    def house(self, metadata: dict[str, Any]) -> dict[str, Any] | None:
        counts = self._branching_counts()
        hub_type = "Hallway" if counts["Hallway"] else "LivingRoom"
        for _ in range(BRANCHING_ATTEMPTS):
            plan = self._plan(counts, hub_type)
            if plan is None:
                continue
            rooms, en_suites, doors = plan
            for room in rooms:
                r = room.rect
                self.writer.add_room(room.id, room.room_type, [(r.x0, r.z0), (r.x0, r.z1), (r.x1, r.z1), (r.x1, r.z0)])
            for a, b in doors:
                self._door(rooms[a], rooms[b], _shared_edge(rooms[a].rect, rooms[b].rect))
            self._front_door(rooms[0], rooms)
            for room in rooms:
                self._windows(room, rooms)
            for room in rooms:
                self._furnish(room)
            order = ("Hallway", "LivingRoom", "Kitchen", "Bedroom", "Bathroom")
            types = [room.room_type for room in rooms]
            spec = "+".join(f"{types.count(t)}-{t}" for t in order if t in types)
            return self.writer.house({**metadata, "roomSpecId": f"branching:{spec}",
                                      "hub": rooms[0].id, "enSuites": {rooms[b].id: rooms[a].id for b, a in en_suites.items()}})
        return None

    def _branching_counts(self) -> dict[str, int]:
        counts, weights = zip(*self.p.branching_compositions)
        return counts[int(self.rng.choice(len(counts), p=np.array(weights) / sum(weights)))]

    def _units(self, counts: dict[str, int], hub_type: str) -> list[_Unit]:
        beds, baths = counts["Bedroom"], counts["Bathroom"]
        en_suites = min(baths - 1, beds)  # one bathroom at least stays shared, off the hub
        types: list[tuple[str, ...]] = [("Bedroom", "Bathroom") if i < en_suites else ("Bedroom",) for i in range(beds)]
        types += [("Bathroom",)] * (baths - en_suites) + [("Kitchen",)] * counts["Kitchen"]
        types += [("LivingRoom",)] * (counts["LivingRoom"] - (hub_type == "LivingRoom"))
        return [_Unit(t, tuple(self._area(room) for room in t)) for t in types]

    def _plan(self, counts: dict[str, int], hub_type: str
              ) -> tuple[list[_Room], dict[int, int], list[tuple[int, int]]] | None:
        """Rooms (the hub first), en-suite -> bedroom indices into them, and the doors as index
        pairs; None when the drawn plan breaks a rule (a room too thin, a bathroom off its place,
        a hub with fewer than MIN_HUB_DOORS doors)."""
        units = self._units(counts, hub_type)
        order = [int(i) for i in self.rng.permutation(len(units))]
        aspect = self.rng.uniform(1.0, 1.6)
        coins = [bool(c < 0.5) for c in self.rng.uniform(size=len(units) + 1)]
        rooms_area = sum(u.area for u in units)
        if hub_type == "Hallway":
            width = round(math.sqrt(rooms_area * aspect), 2)
            hub_area = width * round(float(self.rng.uniform(*HALLWAY_WIDTH_M)), 2)
            flank_counts: tuple[int, ...] = (0,)
        else:
            hub_area = self._area("LivingRoom")
            width = round(math.sqrt((rooms_area + hub_area) * aspect), 2)
            flank_counts = tuple(range(min(2, len(order) - 1) + 1))
        # A living room is flanked by the first 0, 1 or 2 units of the order: whichever plan
        # leaves its most elongated room closest to square.
        best = None
        for k in flank_counts:
            placed, pairs = _arrange(hub_type, hub_area, units, order, k, width, coins)
            worst = max(max(r.width, r.depth) / max(min(r.width, r.depth), 1e-9) for _, r in placed)
            if best is None or worst < best[0]:
                best = (worst, placed, pairs)
        _, placed, pairs = best
        rooms = [_Room(f"room|{n + 2}", t, r, n + 2) for n, (t, r) in enumerate(placed)]
        if any(min(r.rect.width, r.rect.depth) < (HALLWAY_WIDTH_M[0] if r.room_type == "Hallway" else MIN_ROOM_SIDE_M)
               for r in rooms):
            return None
        en_suites = dict(pairs)
        doors = self._door_plan(rooms, en_suites)
        return None if doors is None else (rooms, en_suites, doors)

    def _door_plan(self, rooms: list[_Room], en_suites: dict[int, int]) -> list[tuple[int, int]] | None:
        """Which rooms a door joins (index pairs): the hub to every room touching it but the
        en-suites, each en-suite to its bedroom, the rest by a spanning tree weighted by
        ProcTHOR's door counts, never through a bathroom."""
        edges = {}
        for i, a in enumerate(rooms):
            for j in range(i + 1, len(rooms)):
                edge = _shared_edge(a.rect, rooms[j].rect)
                if edge is not None and edge[3] - edge[2] >= 1.4:
                    edges[(i, j)] = edges[(j, i)] = edge
        if any((bath, bed) not in edges for bath, bed in en_suites.items()):
            return None
        hub_doors = [j for j in range(1, len(rooms)) if (0, j) in edges and j not in en_suites]
        shared_baths = [j for j, r in enumerate(rooms) if r.room_type == "Bathroom" and j not in en_suites]
        if len(hub_doors) < MIN_HUB_DOORS or any(j not in hub_doors for j in shared_baths):
            return None
        doors = [(0, j) for j in hub_doors] + [(bed, bath) for bath, bed in en_suites.items()]
        tree = {0, *hub_doors}
        tree |= {bath for bath, bed in en_suites.items() if bed in tree}
        while len(tree) < len(rooms):
            options = [(i, j) for (i, j) in edges if i in tree and j not in tree
                       and rooms[i].room_type != "Bathroom" and j not in en_suites]
            if not options:
                return None
            weights = np.array([self.p.doors.get(frozenset((rooms[i].room_type, rooms[j].room_type)), 0.0) + 1.0
                                for i, j in options])
            i, j = options[int(self.rng.choice(len(options), p=weights / weights.sum()))]
            doors.append((i, j))
            tree.add(j)
            tree |= {bath for bath, bed in en_suites.items() if bed == j}
        return doors


def _arrange(hub_type: str, hub_area: float, units: list[_Unit], order: list[int], flanks: int, width: float,
             coins: list[bool]) -> tuple[list[tuple[str, Rect]], list[tuple[int, int]]]:
    """The branching plan's rectangles, the hub first: a band across the house (x) holding the
    hub and its first `flanks` units of `order`, the other units in two rows below and above it
    (each unit to the lighter row), every rectangle's area its rooms' drawn area. `coins` are
    fair coin flips drawn beforehand (which side a single flank takes, how a pair is split)."""
    band = round((hub_area + sum(units[i].area for i in order[:flanks])) / width, 2)
    rows: tuple[list[int], list[int]] = ([], [])
    loads = [0.0, 0.0]
    for i in order[flanks:]:
        side = 0 if loads[0] <= loads[1] else 1
        rows[side].append(i)
        loads[side] += units[i].area
    below, above = (round(load / width, 2) for load in loads)
    placed: list[tuple[str, Rect]] = [(hub_type, Rect(0.0, below, width, below + band))]
    pairs: list[tuple[int, int]] = []  # (bathroom, bedroom) positions in `placed`

    def put(i: int, rect: Rect, hub_side: int) -> None:
        unit = units[i]
        if len(unit.types) == 1:
            placed.append((unit.types[0], rect))
            return
        bed, bath = _split_pair(rect, unit.areas, hub_side, coins[i])
        placed.extend((("Bedroom", bed), ("Bathroom", bath)))
        pairs.append((len(placed) - 1, len(placed) - 2))

    if flanks:
        left = order[0] if flanks == 2 or coins[-1] else None
        right = next((i for i in order[:flanks] if i != left), None)
        x0 = round(units[left].area / band, 2) if left is not None else 0.0
        x1 = round(width - units[right].area / band, 2) if right is not None else width
        placed[0] = (hub_type, Rect(x0, below, x1, below + band))
        if left is not None:
            put(left, Rect(0.0, below, x0, below + band), 3)
        if right is not None:
            put(right, Rect(x1, below, width, below + band), 2)
    for members, z0, z1, hub_side in ((rows[0], 0.0, below, 1), (rows[1], below + band, below + band + above, 0)):
        x, total = 0.0, sum(units[i].area for i in members)
        for n, i in enumerate(members):
            end = width if n == len(members) - 1 else round(x + width * units[i].area / total, 2)
            put(i, Rect(x, z0, end, z1), hub_side)
            x = end
    return placed, pairs


def _split_pair(rect: Rect, areas: tuple[float, ...], hub_side: int, first: bool) -> tuple[Rect, Rect]:
    """A bedroom and its en-suite in one rectangle (bedroom, bathroom): the bedroom on the hub's
    side (0: z0, 1: z1, 2: x0, 3: x1) and the bathroom behind it when both keep
    MIN_ROOM_SIDE_M, else side by side along the hub's wall (`first`: the bedroom at the low end)."""
    share = areas[0] / sum(areas)
    if hub_side in (0, 1):
        cut = round(rect.z0 + rect.depth * (share if hub_side == 0 else 1 - share), 2)
        near, far = Rect(rect.x0, rect.z0, rect.x1, cut), Rect(rect.x0, cut, rect.x1, rect.z1)
        behind = min(cut - rect.z0, rect.z1 - cut) >= MIN_ROOM_SIDE_M
    else:
        cut = round(rect.x0 + rect.width * (share if hub_side == 2 else 1 - share), 2)
        near, far = Rect(rect.x0, rect.z0, cut, rect.z1), Rect(cut, rect.z0, rect.x1, rect.z1)
        behind = min(cut - rect.x0, rect.x1 - cut) >= MIN_ROOM_SIDE_M
    if behind:
        return (far, near) if hub_side in (1, 3) else (near, far)
    if hub_side in (0, 1):
        cut = round(rect.x0 + rect.width * (share if first else 1 - share), 2)
        a, b = Rect(rect.x0, rect.z0, cut, rect.z1), Rect(cut, rect.z0, rect.x1, rect.z1)
    else:
        cut = round(rect.z0 + rect.depth * (share if first else 1 - share), 2)
        a, b = Rect(rect.x0, rect.z0, rect.x1, cut), Rect(rect.x0, cut, rect.x1, rect.z1)
    return (a, b) if first else (b, a)


def _slice(rect: Rect, areas: list[float]) -> list[Rect]:
    """Cut `rect` into len(areas) rectangles in proportion to the areas, in list order."""
    if len(areas) == 1:
        return [rect]
    total = sum(areas)
    best = min(range(1, len(areas)), key=lambda k: abs(sum(areas[:k]) - total / 2))
    fraction = sum(areas[:best]) / total
    if rect.width >= rect.depth:
        cut = round(rect.x0 + rect.width * fraction, 2)
        first, second = Rect(rect.x0, rect.z0, cut, rect.z1), Rect(cut, rect.z0, rect.x1, rect.z1)
    else:
        cut = round(rect.z0 + rect.depth * fraction, 2)
        first, second = Rect(rect.x0, rect.z0, rect.x1, cut), Rect(rect.x0, cut, rect.x1, rect.z1)
    return _slice(first, areas[:best]) + _slice(second, areas[best:])


def _shared_edge(a: Rect, b: Rect) -> tuple[str, float, float, float] | None:
    """("x", x, z_lo, z_hi) when two rooms touch along a line of constant x, ("z", z, x_lo, x_hi)
    along a line of constant z, None when they do not share a stretch of wall."""
    for line, touching in ((a.x1, abs(a.x1 - b.x0) < 1e-6), (a.x0, abs(a.x0 - b.x1) < 1e-6)):
        lo, hi = max(a.z0, b.z0), min(a.z1, b.z1)
        if touching and hi > lo:
            return "x", line, lo, hi
    for line, touching in ((a.z1, abs(a.z1 - b.z0) < 1e-6), (a.z0, abs(a.z0 - b.z1) < 1e-6)):
        lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
        if touching and hi > lo:
            return "z", line, lo, hi
    return None


def _side_of(rect: Rect, axis: str, line: float) -> int:
    if axis == "x":
        return 2 if abs(line - rect.x0) < 1e-6 else 3
    return 0 if abs(line - rect.z0) < 1e-6 else 1


def _door_zone(rect: Rect, axis: str, line: float, start: float, end: float) -> Rect:
    """The floor in front of a door inside `rect` that furniture must leave clear."""
    if axis == "x":
        inward = 1 if abs(line - rect.x0) < 1e-6 else -1
        x0, x1 = sorted((line, line + inward * DOOR_CLEARANCE_M))
        return Rect(x0, start - 0.15, x1, end + 0.15)
    inward = 1 if abs(line - rect.z0) < 1e-6 else -1
    z0, z1 = sorted((line, line + inward * DOOR_CLEARANCE_M))
    return Rect(start - 0.15, z0, end + 0.15, z1)


def _exterior_sides(room: _Room, rooms: list[_Room]) -> list[tuple[int, float, float]]:
    """(side, start, end) stretches of the room's walls that no other room shares."""
    r = room.rect
    out = []
    for side, line, lo, hi, axis in ((0, r.z0, r.x0, r.x1, "z"), (1, r.z1, r.x0, r.x1, "z"),
                                     (2, r.x0, r.z0, r.z1, "x"), (3, r.x1, r.z0, r.z1, "x")):
        covered = []
        for other in rooms:
            if other is room:
                continue
            o = other.rect
            if axis == "z" and (abs(o.z1 - line) < 1e-6 or abs(o.z0 - line) < 1e-6):
                covered.append((o.x0, o.x1))
            if axis == "x" and (abs(o.x1 - line) < 1e-6 or abs(o.x0 - line) < 1e-6):
                covered.append((o.z0, o.z1))
        for s0, s1 in subtract_intervals(lo, hi, covered):
            out.append((side, s0, s1))
    return out


def _span_on(rect: Rect, side: int, lo: float, hi: float, width: float,
             rng: np.random.Generator) -> tuple[tuple[float, float], tuple[float, float]]:
    start = round(_uniform(rng, lo + 0.3, hi - 0.3 - width), 3)  # the middle of a tight stretch
    if side == 0:
        return (start, rect.z0), (start + width, rect.z0)
    if side == 1:
        return (start, rect.z1), (start + width, rect.z1)
    if side == 2:
        return (rect.x0, start), (rect.x0, start + width)
    return (rect.x1, start), (rect.x1, start + width)


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Uniform in [lo, hi]; the middle when the interval is empty (a tight fit)."""
    return float(rng.uniform(lo, hi)) if hi > lo else (lo + hi) / 2


def _footprint(x: float, z: float, sx: float, sz: float, yaw: float) -> Rect:
    ex, ez = (sx, sz) if round(yaw) % 180 == 0 else (sz, sx)
    return Rect(x - ex / 2, z - ez / 2, x + ex / 2, z + ez / 2)
