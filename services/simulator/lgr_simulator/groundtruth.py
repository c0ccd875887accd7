"""Ground truth of a house, for evaluation only (never published to the mapper or navigator).

- `navigable`: grid cells (row along z, col along x, `lgr_common.geometry.GridFrame`) whose
  centre the robot can stand on: on a floor, and farther than the robot radius from every
  obstacle of `PlanView` (so the grid is inflated by the radius by construction);
- geodesic distances: Dijkstra over navigable cells with 16 neighbours (the 8 of the octile
  metric plus the knight moves, none cutting a blocked corner) finds the way; its path is then
  pulled taut with the exact swept-disc test (`PlanView.shorten`), so a length is that of a
  real any-angle path (a grid metric alone overestimates: 8 neighbours by up to 8 %, 16 by up
  to 3 %, plus the detour of cell centres around every corner);
- object instances (ids shared with the segmentation) with type, room and footprint;
- the success test of DESIGN §7 and distances to its region, per target type, cached;
- samplers of start poses and of episodes, deterministic for a seed.

One GroundTruth per house is shared by every robot and reused by every episode, so fields are
computed lazily once, under a lock.
"""

from __future__ import annotations

import math
import threading
import zlib
from dataclasses import dataclass

import numpy as np
from lgr_common.errors import HouseError
from lgr_common.geometry import GridFrame
from lgr_common.messages import EpisodeSpec, RobotPose
from lgr_common.vocabulary import LABELS, TARGET_TYPES, label_of, type_of
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from lgr_simulator import planar
from lgr_simulator.config import SimulatorConfig
from lgr_simulator.house import House, Room
from lgr_simulator.plan import PlanView

# (drow, dcol) of each undirected move, with the cells it passes beside (all must be navigable).
_MOVES: tuple[tuple[tuple[int, int], tuple[tuple[int, int], ...]], ...] = (
    ((0, 1), ()),
    ((1, 0), ()),
    ((1, 1), ((0, 1), (1, 0))),
    ((1, -1), ((0, -1), (1, 0))),
    ((1, 2), ((0, 1), (1, 1))),
    ((2, 1), ((1, 0), (1, 1))),
    ((1, -2), ((0, -1), (1, -1))),
    ((2, -1), ((1, 0), (1, -1))),
)
GRID_MARGIN_M = 0.5
MAX_START_DRAWS = 100
SNAP_CELLS = 2
"""A pose whose own cell is not navigable (closer than a cell to an obstacle) is measured from
the best navigable cell within this many cells."""


@dataclass(frozen=True)
class Instance:
    """One object of the house, as the evaluation sees it."""

    id: int
    """Instance id, the value of its pixels in the `instances` image."""
    object_id: str
    asset_id: str
    object_type: str
    label: str
    room_id: str
    room_type: str
    position: tuple[float, float, float]
    """Box centre (x, y, z)."""
    size: tuple[float, float, float]
    yaw_deg: float
    parent: int
    footprint: np.ndarray
    """(4, 2) corners (x, z)."""


class GroundTruth:
    def __init__(self, house: House, config: SimulatorConfig, plan: PlanView | None = None) -> None:
        self.house = house
        self.config = config
        self.plan = plan or PlanView(house, config)
        res = config.grid_resolution_m
        x0, z0, x1, z1 = house.bounds()
        self.frame = GridFrame(x0 - GRID_MARGIN_M, z0 - GRID_MARGIN_M, res,
                               math.ceil((z1 - z0 + 2 * GRID_MARGIN_M) / res),
                               math.ceil((x1 - x0 + 2 * GRID_MARGIN_M) / res))
        self.navigable = self.plan.free_cells(self.frame)
        self.instances = tuple(self._instance(obj) for obj in house.objects)
        self._node = np.full(self.navigable.shape, -1, dtype=np.int64)
        self._cells = np.argwhere(self.navigable)
        self._node[self.navigable] = np.arange(len(self._cells))
        self._graph = self._build_graph()
        _, self._component = connected_components(self._graph, directed=False)
        sizes = np.bincount(self._component) if len(self._component) else np.zeros(1, dtype=np.int64)
        self._main = int(np.argmax(sizes)) if len(self._component) else -1
        self._lock = threading.Lock()
        self._fields: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._regions: dict[str, np.ndarray] = {}
        self._room_of_node: np.ndarray | None = None
        self._room_graph: dict[str, frozenset[str]] | None = None

    # -- construction --------------------------------------------------------------------------
    def _instance(self, obj) -> Instance:
        room = self.house.room(obj.room_id)
        return Instance(obj.instance_id, obj.object_id, obj.asset_id, obj.object_type, label_of(obj.object_type),
                        obj.room_id, room.room_type if room else "", obj.position, obj.size, obj.yaw_deg,
                        obj.parent, obj.footprint())

    def _build_graph(self):
        nav, node, res = self.navigable, self._node, self.frame.resolution
        rows, cols = nav.shape
        sources, targets, weights = [], [], []
        for (dr, dc), beside in _MOVES:
            # Pairs (r, c) -> (r + dr, c + dc) inside the grid.
            r0, r1 = 0, rows - dr
            c0, c1 = max(0, -dc), cols - max(0, dc)
            ok = nav[r0:r1, c0:c1] & nav[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
            for br, bc in beside:
                ok &= nav[r0 + br:r1 + br, c0 + bc:c1 + bc]
            rr, cc = np.nonzero(ok)
            rr, cc = rr + r0, cc + c0
            sources.append(node[rr, cc])
            targets.append(node[rr + dr, cc + dc])
            weights.append(np.full(len(rr), res * math.hypot(dr, dc)))
        n = len(self._cells)
        if n == 0:
            return coo_matrix((0, 0)).tocsr()
        s, t, w = np.concatenate(sources), np.concatenate(targets), np.concatenate(weights)
        return coo_matrix((w, (s, t)), shape=(n, n)).tocsr()

    # -- summary -------------------------------------------------------------------------------
    @property
    def navigable_area_m2(self) -> float:
        return float(self.navigable.sum()) * self.frame.resolution ** 2

    def reachable(self) -> np.ndarray:
        """Navigable cells connected to the largest navigable region."""
        out = np.zeros_like(self.navigable)
        if self._main >= 0:
            cells = self._cells[self._component == self._main]
            out[cells[:, 0], cells[:, 1]] = True
        return out

    def unreachable_rooms(self) -> list[Room]:
        """Rooms with no cell in the largest navigable region (no door, or furniture across it)."""
        reachable = self.reachable()
        rows, cols = np.nonzero(reachable)
        x, z = self.frame.to_world(rows, cols)
        out = []
        for room in self.house.rooms:
            if not planar.points_in_polygon(x, z, room.polygon).any():
                out.append(room)
        return out

    def unreachable_instances(self, object_types: list[str] | None = None) -> list[Instance]:
        """Instances of the types (default TARGET_TYPES) whose own success region holds no
        reachable cell: a target the robot can never succeed at."""
        wanted = set(object_types or TARGET_TYPES)
        reachable = self.reachable()
        out = []
        for instance in self.instances:
            if instance.object_type in wanted:
                region = np.zeros_like(self.navigable)
                self._mark_near(region, instance)
                if not (region & reachable).any():
                    out.append(instance)
        return out

    # -- rooms ---------------------------------------------------------------------------------
    def _rooms_of_nodes(self) -> np.ndarray:
        """Index into `house.rooms` of the room whose floor holds each navigable cell's centre
        (-1: none), per graph node; the first room wins on a shared edge."""
        with self._lock:
            if self._room_of_node is None:
                labels = np.full(len(self._cells), -1, dtype=np.int64)
                x, z = self.frame.to_world(self._cells[:, 0], self._cells[:, 1])
                for index, room in enumerate(self.house.rooms):
                    inside = planar.points_in_polygon(x, z, room.polygon) & (labels < 0)
                    labels[inside] = index
                self._room_of_node = labels
            return self._room_of_node

    def room_at(self, x: float, z: float) -> str:
        """The id of the room whose floor holds (x, z) ("" when none does)."""
        return next((r.id for r in self.house.rooms if planar.point_in_polygon(x, z, r.polygon)), "")

    def room_graph(self) -> dict[str, frozenset[str]]:
        """For each room, the rooms the robot can drive into from it directly: those joined to it
        by an edge of the navigable graph, i.e. through a door or an open connection it fits
        through (a door blocked by furniture joins nothing)."""
        labels = self._rooms_of_nodes()
        with self._lock:
            if self._room_graph is None:
                edges = self._graph.tocoo()
                a, b = labels[edges.row], labels[edges.col]
                keep = (a >= 0) & (b >= 0) & (a != b)
                ids = [r.id for r in self.house.rooms]
                neighbours: dict[str, set[str]] = {room_id: set() for room_id in ids}
                for i, j in set(zip(a[keep].tolist(), b[keep].tolist())):
                    neighbours[ids[i]].add(ids[j])
                    neighbours[ids[j]].add(ids[i])
                self._room_graph = {k: frozenset(v) for k, v in neighbours.items()}
            return self._room_graph

    def path_cells(self, x: float, z: float, object_type: str) -> np.ndarray:
        """(N, 2) grid cells (row, col) of the shortest way Dijkstra finds from a pose to the
        type's success region, start first (empty when no path reaches it)."""
        field, predecessors = self._field(object_type)
        snapped = self._snap(x, z, field)
        if snapped is None:
            return np.empty((0, 2), dtype=np.int64)
        node, nodes = int(self._node[snapped]), []
        while node >= 0:
            nodes.append(node)
            node = int(predecessors[node])
        return self._cells[nodes]

    def path_rooms(self, x: float, z: float, object_type: str) -> list[str]:
        """Room ids along the shortest way from a pose to the type's success region, in the
        order it passes them (a room re-entered appears again); cells on no floor are skipped."""
        cells = self.path_cells(x, z, object_type)
        if len(cells) == 0:
            return []
        labels = self._rooms_of_nodes()[self._node[cells[:, 0], cells[:, 1]]]
        ids = [r.id for r in self.house.rooms]
        out: list[str] = []
        for label in labels.tolist():
            if label >= 0 and (not out or out[-1] != ids[label]):
                out.append(ids[label])
        return out

    # -- targets -------------------------------------------------------------------------------
    def instances_of(self, object_type: str) -> list[Instance]:
        return [i for i in self.instances if i.object_type == object_type]

    def footprint_distance(self, x: float, z: float, object_type: str) -> float:
        """Distance from (x, z) to the nearest footprint of any instance of the type (inf if none)."""
        best = math.inf
        point = np.array([[x, z]])
        for instance in self.instances_of(object_type):
            if planar.point_in_polygon(x, z, instance.footprint):
                return 0.0
            a, b = planar.polygon_edges(instance.footprint)
            best = min(best, float(planar.segment_distance(point, a, b).min()))
        return best

    def is_success(self, x: float, z: float, object_type: str) -> bool:
        return self.footprint_distance(x, z, object_type) <= self.config.success_distance_m

    def success_region(self, object_type: str) -> np.ndarray:
        """Navigable cells within the success distance of any instance's footprint."""
        with self._lock:
            region = self._regions.get(object_type)
            if region is None:
                region = self._success_region(object_type)
                self._regions[object_type] = region
            return region

    def _success_region(self, object_type: str) -> np.ndarray:
        region = np.zeros_like(self.navigable)
        for instance in self.instances_of(object_type):
            self._mark_near(region, instance)
        return region & self.navigable

    def _mark_near(self, region: np.ndarray, instance: Instance) -> None:
        """Set the cells within the success distance of one instance's footprint."""
        reach = self.config.success_distance_m
        poly = instance.footprint
        r0, c0 = self.frame.to_cell(poly[:, 0].min() - reach, poly[:, 1].min() - reach)
        r1, c1 = self.frame.to_cell(poly[:, 0].max() + reach, poly[:, 1].max() + reach)
        r0, c0, r1, c1 = max(r0, 0), max(c0, 0), min(r1 + 1, self.frame.rows), min(c1 + 1, self.frame.cols)
        if r0 >= r1 or c0 >= c1:
            return
        rows, cols = np.mgrid[r0:r1, c0:c1]
        x, z = self.frame.to_world(rows, cols)
        points = np.stack([x.ravel(), z.ravel()], axis=1)
        a, b = planar.polygon_edges(poly)
        distance = planar.segment_distance(points, a, b).min(axis=1)
        inside = planar.points_in_polygon(points[:, 0], points[:, 1], poly)
        region[r0:r1, c0:c1] |= ((distance <= reach) | inside).reshape(x.shape)

    def instance_field(self, instance: Instance) -> np.ndarray:
        """Grid-metric metres from every cell to the success region of one instance (inf:
        unreachable or blocked); cached per instance (evaluation bounds: the oracle ranker)."""
        key = f"#instance{instance.id}"
        with self._lock:
            cached = self._fields.get(key)
        if cached is not None:
            return cached[0]
        region = np.zeros_like(self.navigable)
        self._mark_near(region, instance)
        sources = self._node[region & self.navigable]
        field = np.full(self.navigable.shape, np.inf)
        if len(sources):
            field[self.navigable] = dijkstra(self._graph, directed=False, indices=sources, min_only=True)
        with self._lock:
            self._fields[key] = (field, np.empty(0, dtype=np.int64))
        return field

    def distance_field(self, object_type: str) -> np.ndarray:
        """Grid-metric metres from every cell to the type's success region (inf: unreachable or
        blocked). An upper bound of the true geodesic; `distance_to_success` refines it."""
        return self._field(object_type)[0]

    def _field(self, object_type: str) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            cached = self._fields.get(object_type)
        if cached is not None:
            return cached
        region = self.success_region(object_type)
        sources = self._node[region]
        field = np.full(self.navigable.shape, np.inf)
        predecessors = np.full(len(self._cells), -9999, dtype=np.int64)
        if len(sources):
            distances, predecessors, _ = dijkstra(self._graph, directed=False, indices=sources, min_only=True,
                                                  return_predecessors=True)
            field[self.navigable] = distances
        with self._lock:
            self._fields[object_type] = (field, predecessors)
        return field, predecessors

    def distance_to_success(self, x: float, z: float, object_type: str) -> float:
        """Geodesic metres from a pose to the success region (0 when the pose succeeds, inf
        when no path reaches it): the taut length of the way Dijkstra finds."""
        if self.is_success(x, z, object_type):
            return 0.0
        field, predecessors = self._field(object_type)
        return self._taut_from(field, predecessors, x, z)

    def geodesic(self, start: tuple[float, float], goal: tuple[float, float]) -> float:
        """Geodesic metres between two poses (inf when no navigable path joins them)."""
        snapped = self._snap(*goal, np.where(self.navigable, 0.0, np.inf))
        if snapped is None:
            return math.inf
        row, col = snapped
        distances, predecessors = dijkstra(self._graph, directed=False, indices=int(self._node[row, col]),
                                           return_predecessors=True)
        field = np.full(self.navigable.shape, np.inf)
        field[self.navigable] = distances
        return self._taut_from(field, predecessors, *start, end=goal)

    def _snap(self, x: float, z: float, field: np.ndarray) -> tuple[int, int] | None:
        """The cell within SNAP_CELLS of (x, z) that minimises field + distance to its centre."""
        row, col = self.frame.to_cell(x, z)
        best, best_cost = None, math.inf
        for r in range(row - SNAP_CELLS, row + SNAP_CELLS + 1):
            for c in range(col - SNAP_CELLS, col + SNAP_CELLS + 1):
                if self.frame.contains(r, c) and math.isfinite(field[r, c]):
                    cost = field[r, c] + math.dist((x, z), self.frame.to_world(r, c))
                    if cost < best_cost:
                        best, best_cost = (r, c), cost
        return best

    def _taut_from(self, field: np.ndarray, predecessors: np.ndarray, x: float, z: float,
                   end: tuple[float, float] | None = None) -> float:
        snapped = self._snap(x, z, field)
        if snapped is None:
            return math.inf
        node = int(self._node[snapped])
        points = [(x, z)]
        while node >= 0:
            points.append(self.frame.to_world(*self._cells[node]))
            node = int(predecessors[node])
        if end is not None:
            points.append(end)
        return self._taut_length(np.array(points))

    def _taut_length(self, points: np.ndarray) -> float:
        path = self.plan.shorten(points)
        return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())

    def target_types(self, allowed: list[str] | None = None) -> list[str]:
        """Object types of the allowed list (default TARGET_TYPES) present and reachable here."""
        wanted = [resolve_type(t) for t in (allowed or list(TARGET_TYPES))]
        reachable = self.reachable()
        out = []
        for object_type in dict.fromkeys(t for t in wanted if t):
            if (self.success_region(object_type) & reachable).any():
                out.append(object_type)
        return out

    # -- samplers ------------------------------------------------------------------------------
    def sample_poses(self, count: int, seed: int) -> list[RobotPose]:
        """Start poses on reachable cell centres with random yaw, deterministic for a seed."""
        cells = np.argwhere(self.reachable())
        if len(cells) == 0:
            return []
        rng = np.random.default_rng([seed, zlib.crc32(self.house.digest.encode())])
        picks = rng.integers(len(cells), size=count)
        yaws = rng.uniform(0.0, 360.0, size=count)
        return [RobotPose(x=x, z=z, yaw_deg=round(float(yaw), 3))
                for (x, z), yaw in ((self.frame.to_world(*cells[i]), y) for i, y in zip(picks, yaws))]

    def episodes(self, house_id: str, count: int, seed: int, targets: list[str] | None = None,
                 min_geodesic_m: float = 3.0) -> list[EpisodeSpec]:
        """ObjectNav episodes (DESIGN §7): a target type present and reachable, drawn uniformly,
        then a reachable start at least `min_geodesic_m` from its success region. Episode i
        depends only on (seed, house id, i), so a longer list extends a shorter one."""
        reachable = self.reachable()
        cells = np.argwhere(reachable)
        fields = {t: self.distance_field(t) for t in self.target_types(targets)}
        fields = {t: f for t, f in fields.items() if np.any(f[reachable] >= min_geodesic_m)}
        if not fields:
            raise HouseError(f"no target type is reachable at least {min_geodesic_m:g} m from any start",
                             path="$.objects")
        types = list(fields)
        episodes = []
        for index in range(count):
            rng = np.random.default_rng([seed, zlib.crc32(house_id.encode()), index])
            object_type = types[int(rng.integers(len(types)))]
            field = fields[object_type]
            far = cells[field[cells[:, 0], cells[:, 1]] >= min_geodesic_m]
            # The grid metric is an upper bound: keep drawing until the taut length qualifies.
            for _ in range(MAX_START_DRAWS):
                row, col = far[int(rng.integers(len(far)))]
                x, z = self.frame.to_world(int(row), int(col))
                shortest = self.distance_to_success(x, z, object_type)
                if shortest >= min_geodesic_m:
                    break
            episodes.append(EpisodeSpec(
                house_id=house_id, index=index, episode_id=f"{house_id}-s{seed}-e{index:03d}",
                start=RobotPose(x=x, z=z, yaw_deg=round(float(rng.uniform(0.0, 360.0)), 3)),
                target=label_of(object_type), target_type=object_type, shortest_path_m=shortest,
            ))
        return episodes


def resolve_type(name: str) -> str | None:
    """A ProcTHOR type from a type ("Toilet") or a plain-words label ("toilet")."""
    if name in LABELS:
        return name
    return type_of(name)
