"""Import of a ProcTHOR house JSON (the ProcTHOR-10K schema, DESIGN §6) into plain geometry.

`parse_house` validates as it reads and raises `HouseError` naming the file, the JSON path of the
first problem (`$.walls[3].polygon`) and what is wrong. The result is immutable and holds what
the world, the motion model and the ground truth need:

- rooms with their floor polygons (x, z);
- walls merged per segment: ProcTHOR lists each wall once per side (two rooms, or a room and
  `wall|exterior|...`), so sides on the same segment become one wall with the union of holes;
- open connections: a side marked `"empty": true` (a kitchen open to a living room) is no wall
  at all: the segment it lies on renders nothing and blocks nothing;
- holes: interior doors are open passages; exterior doors stay closed (the robot stays inside
  the house); windows are cut out of the wall above their sill;
- objects flattened depth-first (children after their parent) with instance ids 1, 2, ... in
  that order: the ids the segmentation and the ground truth share (0 = structure/background).

Positions are box centres in Unity axes (x, z horizontal, y up); a box of an asset is the
`ai2thor_asset_bboxes.csv` size rotated by the object's yaw (degrees about +y).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from lgr_common.errors import HouseError
from lgr_common.messages import HouseRef

from lgr_simulator import planar
from lgr_simulator.priors import assets

POINT_TOLERANCE_M = 1e-3
"""Wall sides whose end points agree to a millimetre are the same wall."""


@dataclass(frozen=True)
class Room:
    id: str
    room_type: str
    polygon: np.ndarray
    """(N, 2) floor polygon, (x, z) metres."""
    floor_material: str = ""
    """`floorMaterial.name` of the file ("" when absent): picks the floor's look."""

    @property
    def area_m2(self) -> float:
        return planar.polygon_area(self.polygon)


@dataclass(frozen=True)
class Hole:
    start_m: float
    end_m: float
    """Along the wall from its end `a`."""
    bottom_m: float
    top_m: float
    kind: str
    """`door` or `window`."""
    source: str
    """The id of the door or window."""


@dataclass(frozen=True)
class Wall:
    ids: tuple[str, ...]
    a: tuple[float, float]
    b: tuple[float, float]
    height_m: float
    holes: tuple[Hole, ...]
    color: tuple[float, float, float] | None
    material: str

    @property
    def length_m(self) -> float:
        return math.dist(self.a, self.b)


@dataclass(frozen=True)
class HouseObject:
    instance_id: int
    object_id: str
    asset_id: str
    object_type: str
    position: tuple[float, float, float]
    """Box centre (x, y, z)."""
    size: tuple[float, float, float]
    """Box size (x, y height, z) in the object's frame."""
    yaw_deg: float
    parent: int
    """Instance id of the receptacle it stands on (0 for floor and wall objects)."""
    room_id: str
    """The room whose floor holds its centre ("" when none does)."""

    def footprint(self) -> np.ndarray:
        """(4, 2) corners (x, z) of its box seen from above."""
        return planar.box_corners(self.position[0], self.position[2], self.size[0], self.size[2], self.yaw_deg)

    @property
    def bottom_m(self) -> float:
        return self.position[1] - self.size[1] / 2

    @property
    def top_m(self) -> float:
        return self.position[1] + self.size[1] / 2


@dataclass(frozen=True)
class Door:
    id: str
    rooms: tuple[str, str]
    exterior: bool


@dataclass(frozen=True)
class House:
    house_id: str
    digest: str
    """sha256 of the canonical JSON: the cache key of everything derived from the house."""
    rooms: tuple[Room, ...]
    walls: tuple[Wall, ...]
    doors: tuple[Door, ...]
    objects: tuple[HouseObject, ...]

    def room(self, room_id: str) -> Room | None:
        return next((r for r in self.rooms if r.id == room_id), None)

    def bounds(self) -> tuple[float, float, float, float]:
        """(min_x, min_z, max_x, max_z) of the floors."""
        points = np.concatenate([r.polygon for r in self.rooms])
        return float(points[:, 0].min()), float(points[:, 1].min()), float(points[:, 0].max()), float(points[:, 1].max())


def digest_of(data: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def read_house_json(path: str | Path) -> dict[str, Any]:
    """Read a house file; a missing or non-JSON file is a HouseError naming it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise HouseError(f"cannot read the file: {exc.strerror or exc}", file=str(path)) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise HouseError(f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", file=str(path)) from None
    return data


def house_json(ref: HouseRef) -> tuple[dict[str, Any], str | None]:
    """The JSON of a house reference and the file it came from (None when inline)."""
    if ref.house is not None:
        return ref.house, None
    return read_house_json(ref.path or ""), ref.path


def parse_house(data: Any, house_id: str, file: str | None = None) -> House:
    """Validate a ProcTHOR house JSON and turn it into geometry; raises HouseError."""
    return _Parser(file).house(data, house_id)


class _Parser:
    def __init__(self, file: str | None) -> None:
        self.file = file
        self.assets = assets()

    def fail(self, path: str, problem: str) -> HouseError:
        return HouseError(problem, file=self.file, path=path)

    # -- typed readers -------------------------------------------------------------------------
    def obj(self, value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(path, f"expected an object, got {_kind(value)}")
        return value

    def field(self, parent: dict[str, Any], key: str, path: str) -> Any:
        if key not in parent:
            raise self.fail(path, f"missing required field `{key}`")
        return parent[key]

    def array(self, value: Any, path: str, min_len: int = 0) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(path, f"expected an array, got {_kind(value)}")
        if len(value) < min_len:
            raise self.fail(path, f"expected at least {min_len} entries, got {len(value)}")
        return value

    def text(self, value: Any, path: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(path, f"expected a non-empty string, got {_kind(value)}")
        return value

    def number(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(path, f"expected a finite number, got {_kind(value)}")
        return float(value)

    def vec3(self, value: Any, path: str, default: float | None = None) -> tuple[float, float, float]:
        value = self.obj(value, path)
        out = []
        for axis in ("x", "y", "z"):
            if axis not in value and default is not None:
                out.append(default)
            else:
                out.append(self.number(self.field(value, axis, path), f"{path}.{axis}"))
        return out[0], out[1], out[2]

    # -- the house -----------------------------------------------------------------------------
    def house(self, data: Any, house_id: str) -> House:
        data = self.obj(data, "$")
        rooms = self.rooms(self.array(self.field(data, "rooms", "$"), "$.rooms", 1))
        room_ids = {r.id for r in rooms}
        raw_walls = self.array(self.field(data, "walls", "$"), "$.walls", 1)
        sides = [self.wall_side(w, f"$.walls[{i}]", room_ids) for i, w in enumerate(raw_walls)]
        by_id = {side["id"]: side for side in sides}
        holes: dict[str, list[Hole]] = {}
        doors: list[Door] = []
        for key in ("doors", "windows"):
            for i, raw in enumerate(self.array(data.get(key, []), f"$.{key}")):
                path = f"$.{key}[{i}]"
                hole, door, wall_id = self.hole(raw, path, key, by_id, room_ids)
                if door is not None:
                    doors.append(door)
                if hole is not None:
                    holes.setdefault(wall_id, []).append(hole)
        walls = _merge_walls(sides, holes)
        objects: list[HouseObject] = []
        for i, raw in enumerate(self.array(data.get("objects", []), "$.objects")):
            self.objects(raw, f"$.objects[{i}]", 0, rooms, objects)
        return House(house_id, digest_of(data), tuple(rooms), walls, tuple(doors), tuple(objects))

    def rooms(self, raw: list[Any]) -> list[Room]:
        rooms, seen = [], set()
        for i, value in enumerate(raw):
            path = f"$.rooms[{i}]"
            room = self.obj(value, path)
            room_id = self.text(self.field(room, "id", path), f"{path}.id")
            if room_id in seen:
                raise self.fail(f"{path}.id", f"duplicate room id {room_id!r}")
            seen.add(room_id)
            room_type = self.text(self.field(room, "roomType", path), f"{path}.roomType")
            points = self.array(self.field(room, "floorPolygon", path), f"{path}.floorPolygon", 3)
            polygon = np.array([
                [self.number(self.field(self.obj(p, f"{path}.floorPolygon[{j}]"), axis, f"{path}.floorPolygon[{j}]"),
                             f"{path}.floorPolygon[{j}].{axis}") for axis in ("x", "z")]
                for j, p in enumerate(points)
            ])
            if planar.polygon_area(polygon) < 1e-4:
                raise self.fail(f"{path}.floorPolygon", "the floor polygon has no area")
            material = room.get("floorMaterial")
            floor = str(material.get("name", "")) if isinstance(material, dict) else ""
            rooms.append(Room(room_id, room_type, polygon, floor))
        return rooms

    def wall_side(self, value: Any, path: str, room_ids: set[str]) -> dict[str, Any]:
        wall = self.obj(value, path)
        wall_id = self.text(self.field(wall, "id", path), f"{path}.id")
        points = self.array(self.field(wall, "polygon", path), f"{path}.polygon")
        if len(points) != 4:
            raise self.fail(f"{path}.polygon", f"a wall polygon has 4 vertices (2 bottom, 2 top), got {len(points)}")
        xyz = [self.vec3(p, f"{path}.polygon[{j}]") for j, p in enumerate(points)]
        ends: list[tuple[float, float]] = []
        for x, _, z in xyz:
            if not any(math.dist((x, z), e) < POINT_TOLERANCE_M for e in ends):
                ends.append((x, z))
        if len(ends) != 2:
            raise self.fail(f"{path}.polygon", f"a wall is a vertical rectangle over 2 floor points, got {len(ends)}")
        heights = [y for _, y, _ in xyz]
        height = max(heights) - min(heights)
        if height <= 0:
            raise self.fail(f"{path}.polygon", "the wall has no height")
        room_id = wall.get("roomId")
        if room_id is not None and room_id not in room_ids:
            raise self.fail(f"{path}.roomId", f"unknown room {room_id!r}")
        material = wall.get("material") if isinstance(wall.get("material"), dict) else {}
        color = material.get("color")
        rgb = None
        if isinstance(color, dict) and all(isinstance(color.get(c), (int, float)) for c in "rgb"):
            rgb = (float(color["r"]), float(color["g"]), float(color["b"]))
        return {"id": wall_id, "a": ends[0], "b": ends[1], "height": height, "color": rgb,
                "material": str(material.get("name", "")), "exterior": "exterior" in wall_id,
                "empty": wall.get("empty") is True}

    def hole(self, value: Any, path: str, key: str, walls: dict[str, dict[str, Any]],
             room_ids: set[str]) -> tuple[Hole | None, Door | None, str]:
        item = self.obj(value, path)
        item_id = str(item.get("id", f"{key}[{path}]"))
        self.asset(item, path)
        wall_id = self.text(self.field(item, "wall0", path), f"{path}.wall0")
        if wall_id not in walls:
            raise self.fail(f"{path}.wall0", f"unknown wall {wall_id!r}")
        wall1 = item.get("wall1")
        rooms = []
        for r in ("room0", "room1"):
            room = item.get(r)
            if room is not None and room not in room_ids:
                raise self.fail(f"{path}.{r}", f"unknown room {room!r}")
            rooms.append(room)
        corners = self.array(self.field(item, "holePolygon", path), f"{path}.holePolygon", 2)
        (x0, y0, _), (x1, y1, _) = (self.vec3(c, f"{path}.holePolygon[{j}]", 0.0) for j, c in enumerate(corners[:2]))
        start, end, bottom, top = min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)
        wall = walls[wall_id]
        if end - start <= 0 or top - bottom <= 0:
            raise self.fail(f"{path}.holePolygon", "the hole has no area")
        if start < -POINT_TOLERANCE_M or end > math.dist(wall["a"], wall["b"]) + POINT_TOLERANCE_M:
            raise self.fail(f"{path}.holePolygon", f"the hole [{start:.3f}, {end:.3f}] m lies outside its wall "
                                                   f"of {math.dist(wall['a'], wall['b']):.3f} m")
        if key == "windows":
            return Hole(start, end, bottom, top, "window", item_id), None, wall_id
        exterior = rooms[0] == rooms[1] or wall["exterior"] or "exterior" in str(wall1 or "")
        door = Door(item_id, (str(rooms[0] or ""), str(rooms[1] or "")), exterior)
        # A closed exterior door keeps the robot inside the house: its wall stays whole.
        return (None if exterior else Hole(start, end, bottom, top, "door", item_id)), door, wall_id

    def asset(self, item: dict[str, Any], path: str) -> str:
        asset_id = self.text(self.field(item, "assetId", path), f"{path}.assetId")
        if asset_id not in self.assets:
            raise self.fail(f"{path}.assetId", f"unknown assetId {asset_id!r} (not in ai2thor_asset_bboxes.csv)")
        return asset_id

    def objects(self, value: Any, path: str, parent: int, rooms: list[Room], out: list[HouseObject]) -> None:
        item = self.obj(value, path)
        object_id = self.text(self.field(item, "id", path), f"{path}.id")
        asset = self.assets[self.asset(item, path)]
        position = self.vec3(self.field(item, "position", path), f"{path}.position")
        rotation = self.vec3(item.get("rotation", {}), f"{path}.rotation", 0.0)
        room_id = next((r.id for r in rooms if planar.point_in_polygon(position[0], position[2], r.polygon)), "")
        instance_id = len(out) + 1
        out.append(HouseObject(instance_id, object_id, asset.asset_id, asset.object_type, position, asset.size,
                               rotation[1] % 360.0, parent, room_id))
        for i, child in enumerate(self.array(item.get("children", []), f"{path}.children")):
            self.objects(child, f"{path}.children[{i}]", instance_id, rooms, out)


def _merge_walls(sides: list[dict[str, Any]], holes: dict[str, list[Hole]]) -> tuple[Wall, ...]:
    """One wall per segment. Holes move from their side's frame into world coordinates and then
    into every wall on the same line that they overlap, so a door cuts both sides even when a
    file splits the two sides of a wall differently."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for side in sides:
        ends = sorted((round(p[0] / POINT_TOLERANCE_M), round(p[1] / POINT_TOLERANCE_M)) for p in (side["a"], side["b"]))
        groups.setdefault(tuple(ends), []).append(side)
    placed: list[tuple[np.ndarray, np.ndarray, Hole]] = []
    for side in sides:
        sa, sb = np.array(side["a"]), np.array(side["b"])
        v = (sb - sa) / np.linalg.norm(sb - sa)
        for hole in holes.get(side["id"], []):  # offsets run from the side's first polygon vertex
            placed.append((sa + v * hole.start_m, sa + v * hole.end_m, hole))
    walls = []
    for group in groups.values():
        if any(s["empty"] for s in group):  # an open connection between two rooms: no wall there
            continue
        group.sort(key=lambda s: s["exterior"])  # an interior side names the wall and its colour
        first = group[0]
        a, b = np.array(first["a"]), np.array(first["b"])
        length = float(np.linalg.norm(b - a))
        v = (b - a) / length
        n = np.array([-v[1], v[0]])
        merged: dict[tuple[str, float, float], Hole] = {}
        for p0, p1, hole in placed:
            if abs((p0 - a) @ n) > POINT_TOLERANCE_M or abs((p1 - a) @ n) > POINT_TOLERANCE_M:
                continue
            s0, s1 = sorted((float((p0 - a) @ v), float((p1 - a) @ v)))
            s0, s1 = max(s0, 0.0), min(s1, length)
            if s1 - s0 > POINT_TOLERANCE_M:
                merged[(hole.source, round(s0, 3), round(s1, 3))] = Hole(s0, s1, hole.bottom_m, hole.top_m,
                                                                           hole.kind, hole.source)
        ordered = tuple(sorted(merged.values(), key=lambda h: (h.start_m, h.bottom_m)))
        walls.append(Wall(tuple(s["id"] for s in group), first["a"], first["b"], max(s["height"] for s in group),
                          ordered, first["color"], first["material"]))
    return tuple(walls)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {value}"
    if isinstance(value, (int, float)):
        return f"number {value}"
    if isinstance(value, str):
        return f"string {value!r}" if len(value) < 40 else "a string"
    return {"dict": "an object", "list": "an array"}.get(type(value).__name__, type(value).__name__)
