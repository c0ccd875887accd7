"""Objects that move between two searches: a new layout of a house where each object moved to
another plausible place with probability `p` (`lgr eval --sequence … --move-prob p`).

Plausible comes from the house's own layout, never from outside statistics:
- **a floor object** (a bed, a chair, a toilet: no receptacle under it, its box on the floor)
  moves, with everything on it, to a free spot of a room of the same type as a room where its
  type stands in this house (usually its own room), keeping its yaw. Free: every point of its
  footprint at least `clearance_m` from walls, the floor's edge and every other blocking object
  (so a robot still passes around it: the default is the robot's diameter plus a margin), and
  its centre at least `door_clearance_m` plus its half diagonal from every door, so no passage
  is ever closed. No such spot in `tries` draws: it stays.
- **an object on a receptacle** (a plant on a table) moves onto another receptacle of a type
  that holds an object of its type in this house (else another instance of its receptacle's
  type, else another spot on the same one), at a uniform spot of its top, inside its footprint.
- **wall objects** (paintings, wall-mounted televisions: no receptacle, box off the floor) and
  built-in ones (`BUILT_IN`: sinks, kitchen units, fittings) stay.

Pure: house JSON in, new house JSON out (a deep copy); the same rng gives the same layout.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lgr_simulator import planar
from lgr_simulator.config import SimulatorConfig
from lgr_simulator.house import House, HouseObject, parse_house
from lgr_simulator.plan import PlanView

FLOOR_TOLERANCE_M = 0.05
"""A box whose bottom is this close to the floor stands on it."""
BUILT_IN = frozenset({"Bathtub", "BathtubBasin", "CounterTop", "Countertop", "Faucet", "Fridge", "ShowerCurtain",
                      "ShowerDoor", "ShowerHead", "Sink", "SinkBasin", "StoveBurner", "StoveKnob", "ToiletPaperHanger",
                      "TowelHolder", "Window", "Doorframe", "Doorway", "Blinds", "LightSwitch"})
"""Types that are part of the building (plumbing, kitchen units, fittings): they never move,
nor does what is fixed to them."""


@dataclass(frozen=True)
class Moved:
    object_id: str
    object_type: str
    before: tuple[float, float, float]
    after: tuple[float, float, float]
    onto: str | None = None
    """The receptacle's object id, for an object moved onto one."""


def _nodes(data: dict[str, Any]) -> list[tuple[dict[str, Any], dict[str, Any] | None]]:
    """Every object node of the JSON with its parent node, depth-first: the parser's instance order."""
    out: list[tuple[dict[str, Any], dict[str, Any] | None]] = []

    def walk(node: dict[str, Any], parent: dict[str, Any] | None) -> None:
        out.append((node, parent))
        for child in node.get("children", []):
            walk(child, node)

    for node in data.get("objects", []):
        walk(node, None)
    return out


def _shift(node: dict[str, Any], dx: float, dz: float, dy: float = 0.0) -> None:
    """Move a node and everything on it."""
    node["position"] = {"x": node["position"]["x"] + dx, "y": node["position"]["y"] + dy,
                        "z": node["position"]["z"] + dz}
    for child in node.get("children", []):
        _shift(child, dx, dz, dy)


def _door_centres(house: House) -> np.ndarray:
    centres = []
    for wall in house.walls:
        a, b = np.array(wall.a), np.array(wall.b)
        v = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        for hole in wall.holes:
            if hole.kind == "door":
                centres.append(a + v * (hole.start_m + hole.end_m) / 2)
    return np.array(centres).reshape(-1, 2)


def _footprint_samples(cx: float, cz: float, obj: HouseObject, n: int = 5) -> np.ndarray:
    u = np.linspace(-0.5, 0.5, n)
    gx, gz = np.meshgrid(u * obj.size[0], u * obj.size[2])
    yaw = math.radians(obj.yaw_deg)
    # Unity's yaw turns +z towards +x: local (x, z) -> world.
    x = cx + gx * math.cos(yaw) + gz * math.sin(yaw)
    z = cz - gx * math.sin(yaw) + gz * math.cos(yaw)
    return np.stack([x.ravel(), z.ravel()], axis=1)


def rearrange(data: dict[str, Any], house_id: str, p: float, rng: np.random.Generator,
              config: SimulatorConfig | None = None, clearance_m: float = 0.5, door_clearance_m: float = 0.6,
              tries: int = 60) -> tuple[dict[str, Any], list[Moved]]:
    """A new layout of the house JSON `data` and what moved (see the module docstring)."""
    config = config or SimulatorConfig()
    out = copy.deepcopy(data)
    house = parse_house(out, house_id)
    nodes = _nodes(out)
    objects = list(house.objects)  # instance id i is objects[i - 1] and nodes[i - 1]
    by_id = {o.instance_id: o for o in objects}
    rooms = {r.id: r for r in house.rooms}
    doors = _door_centres(house)
    moved: list[Moved] = []

    def on_floor(o: HouseObject) -> bool:
        return o.parent == 0 and o.bottom_m <= FLOOR_TOLERANCE_M and o.object_type not in BUILT_IN

    def blocks(o: HouseObject) -> bool:
        return o.bottom_m < config.robot_height_m and o.top_m > config.min_obstacle_height_m

    floor_room_types: dict[str, set[str]] = {}
    for o in objects:
        if on_floor(o) and o.room_id in rooms:
            floor_room_types.setdefault(o.object_type, set()).add(rooms[o.room_id].room_type)
    # -- floor objects ------------------------------------------------------------------------------
    for index, obj in enumerate(objects):
        if not on_floor(obj) or rng.random() >= p:
            continue
        current = [o for o in objects if o.instance_id != obj.instance_id]
        plan = PlanView(dataclasses.replace(house, objects=tuple(o for o in current if blocks(o))), config)
        allowed = [r for r in house.rooms if r.room_type in floor_room_types.get(obj.object_type, set())]
        if not allowed:
            continue
        half_diagonal = math.hypot(obj.size[0], obj.size[2]) / 2
        for _ in range(tries):
            room = allowed[int(rng.integers(len(allowed)))]
            x0, z0 = room.polygon.min(axis=0)
            x1, z1 = room.polygon.max(axis=0)
            cx, cz = float(rng.uniform(x0, x1)), float(rng.uniform(z0, z1))
            samples = _footprint_samples(cx, cz, obj)
            if not planar.points_in_polygon(samples[:, 0], samples[:, 1], room.polygon).all():
                continue
            if len(doors) and np.hypot(doors[:, 0] - cx, doors[:, 1] - cz).min() < door_clearance_m + half_diagonal:
                continue
            if blocks(obj) and plan.clearance(samples).min() < clearance_m:
                continue
            if not blocks(obj) and plan.inside_obstacle(samples).any():
                continue
            dx, dz = cx - obj.position[0], cz - obj.position[2]
            _shift(nodes[index][0], dx, dz)
            # Its children travel with it (instance ids after it, until the next non-descendant).
            descendants = _descendants(objects, obj.instance_id)
            for d in [obj.instance_id, *descendants]:
                o = by_id[d]
                by_id[d] = dataclasses.replace(o, position=(o.position[0] + dx, o.position[1], o.position[2] + dz),
                                               room_id=room.id if d == obj.instance_id else o.room_id)
            objects = [by_id[o.instance_id] for o in objects]
            moved.append(Moved(obj.object_id, obj.object_type, obj.position, by_id[obj.instance_id].position))
            break
    # -- objects on receptacles -----------------------------------------------------------------------
    holders: dict[str, set[str]] = {}
    for o in objects:
        if o.parent:
            holders.setdefault(o.object_type, set()).add(by_id[o.parent].object_type)
    receptacles = [o for o in objects if o.parent == 0 and o.bottom_m <= FLOOR_TOLERANCE_M
                   and any(c.parent == o.instance_id for c in objects)]
    relocations: list[tuple[int, int, tuple[float, float, float]]] = []
    for obj in objects:
        if not obj.parent or obj.object_type in BUILT_IN or rng.random() >= p:
            continue
        parent = by_id[obj.parent]
        kinds = holders.get(obj.object_type, set())
        options = [r for r in receptacles if r.object_type in kinds and r.instance_id != parent.instance_id]
        options = options or [r for r in receptacles if r.object_type == parent.object_type
                              and r.instance_id != parent.instance_id] or [parent]
        target = options[int(rng.integers(len(options)))]
        if obj.size[0] > target.size[0] or obj.size[2] > target.size[2]:
            continue
        u = rng.uniform(-0.5, 0.5, 2) * (np.array([target.size[0], target.size[2]]) - [obj.size[0], obj.size[2]])
        yaw = math.radians(target.yaw_deg)
        x = target.position[0] + u[0] * math.cos(yaw) + u[1] * math.sin(yaw)
        z = target.position[2] - u[0] * math.sin(yaw) + u[1] * math.cos(yaw)
        y = target.top_m + obj.size[1] / 2
        relocations.append((obj.instance_id, target.instance_id, (float(x), float(y), float(z))))
    for instance_id, target_id, position in relocations:
        node, parent_node = nodes[instance_id - 1]
        before = by_id[instance_id].position
        _shift(node, position[0] - before[0], position[2] - before[2], position[1] - before[1])
        target_node = nodes[target_id - 1][0]
        if parent_node is not target_node:
            parent_node["children"] = [c for c in parent_node["children"] if c is not node]
            target_node.setdefault("children", []).append(node)
        moved.append(Moved(by_id[instance_id].object_id, by_id[instance_id].object_type, before, position,
                           onto=by_id[target_id].object_id))
    return out, moved


def _descendants(objects: list[HouseObject], instance_id: int) -> list[int]:
    out, frontier = [], {instance_id}
    for o in objects:  # depth-first order: descendants follow their ancestor
        if o.parent in frontier:
            out.append(o.instance_id)
            frontier.add(o.instance_id)
    return out
