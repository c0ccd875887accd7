"""Small hand-made houses for the simulator's tests, written with the package's own writer."""

from __future__ import annotations

from typing import Any

from lgr_simulator.writer import HouseWriter


def obj(object_id: str, asset_id: str, x: float, y: float, z: float, yaw: float = 0.0,
        children: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    return {"id": object_id, "assetId": asset_id, "position": {"x": x, "y": y, "z": z},
            "rotation": {"x": 0, "y": yaw, "z": 0}, "children": children or []}


def single_room(width: float = 6.0, depth: float = 4.0, objects: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """One empty (or furnished) rectangular living room, corner at the origin."""
    writer = HouseWriter()
    writer.add_room("room|0", "LivingRoom", [(0, 0), (0, depth), (width, depth), (width, 0)])
    for o in objects or []:
        writer.add_object(o)
    return writer.house()


def l_corridor(long_m: float = 6.0, width_m: float = 0.6) -> dict[str, Any]:
    """An L-shaped corridor: along +x from (0, 0) to (long, width), then along +z up to long."""
    writer = HouseWriter()
    w, l = width_m, long_m
    writer.add_room("room|0", "LivingRoom", [(0, 0), (0, w), (l - w, w), (l - w, l), (l, l), (l, 0)])
    return writer.house()


def two_rooms(door: bool = True) -> dict[str, Any]:
    """A living room and a bathroom side by side, with or without a door between them."""
    writer = HouseWriter()
    writer.add_room("room|1", "LivingRoom", [(0, 0), (0, 4), (4, 4), (4, 0)])
    writer.add_room("room|2", "Bathroom", [(4, 0), (4, 4), (7, 4), (7, 0)])
    if door:
        writer.add_door("door|1|2", "Doorway_10", "room|1", "room|2", (4, 1.5), (4, 2.5))
    writer.add_object(obj("2|0", "Toilet_2", 6.6, 0.47, 3.6, 180))
    return writer.house()


def open_plan(empty: bool = True) -> dict[str, Any]:
    """A kitchen open to a living room, as ProcTHOR writes it: the wall sides on their shared
    segment are marked `"empty": true`. No door connects them."""
    data = two_rooms(door=False)
    for wall in data["walls"]:
        if wall["id"] in _shared_sides(data):
            wall["empty"] = empty
    return data


def _shared_sides(data: dict[str, Any]) -> set[str]:
    """Wall sides on the x = 4 segment between the two rooms of `two_rooms`."""
    return {w["id"] for w in data["walls"] if "exterior" not in w["id"]
            and all(abs(p["x"] - 4.0) < 1e-6 for p in w["polygon"])}
