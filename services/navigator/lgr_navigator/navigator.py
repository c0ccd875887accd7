"""The navigator's decisions for one episode, pure and synchronous: from a map state and a pose
to the next subgoal, its path and its waypoints (the episode loop in `episode.py` does the I/O).

Per viewpoint it builds the cost map (inflated grid plus the bumper contacts seen in this
episode), runs one Dijkstra from the robot, and then:
1. if the target is in the object memory, drives to the nearest reachable cell within the
   success distance of a detected instance (or, when none is reachable yet, to the frontier that
   best approaches it); a target detected only once is first looked at again from a couple of
   metres away and dismissed when it is not seen again (detectors have false positives);
2. otherwise lets the subgoal policy pick among the reachable frontiers, keeping the current
   subgoal unless the new one is clearly better (hysteresis) and abandoning subgoals the robot
   oscillates to and from, or drives towards without getting closer;
3. when no frontier is left, looks again from the nearest reachable place away from every
   viewpoint so far (a lookout: detectors miss things), and stops only when there is none.
Frontiers it cannot reach are returned in `Decision.unreachable`, for the mapper.
"""

from __future__ import annotations

import logging
import math
import zlib
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from lgr_common.errors import PlanningError
from lgr_common.messages import FoundBy, MapState, ObjectInstance, RememberedObject, RobotPose
from lgr_common.messages.navigation import StopReason

from lgr_navigator.config import NavigatorConfig
from lgr_navigator.costmap import CostMap, disk_cells
from lgr_navigator.map_search import LOOKOUT_RADIUS_M, MapSearch, in_sight, in_sight_from
from lgr_navigator.planning import Cell, DistanceField, GridPlanner, Path, simplify
from lgr_navigator.policies import Candidate, PolicyContext, SubgoalPolicy

log = logging.getLogger(__name__)

SubgoalKind = Literal["frontier", "target", "verify", "approach", "lookout", "recall"]


@dataclass(frozen=True)
class Subgoal:
    kind: SubgoalKind
    goal: Cell
    goal_xz: tuple[float, float]
    path: Path
    waypoints: list[tuple[float, float]]
    """World (x, z) points to drive through, the robot's position excluded."""
    frontier_id: int | None = None


@dataclass(frozen=True)
class Decision:
    subgoal: Subgoal | None = None
    stop: StopReason | None = None
    unreachable: list[int] = field(default_factory=list)
    """Frontier ids found unreachable (or abandoned) while deciding, to report to the mapper."""
    absent: list[int] = field(default_factory=list)
    """Remembered places (MRID item ids) looked at and found empty, to report to MRID."""


def policy_rng(seed: int, episode_id: str, viewpoint: int) -> np.random.Generator:
    """The policy's generator for one viewpoint: a stable hash, never Python's `hash()`."""
    return np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(episode_id.encode()), viewpoint])


XZ = tuple[float, float]


def truncate(points: list[XZ], start: XZ, limit_m: float) -> list[XZ]:
    """The polyline start -> points cut after `limit_m` of length (the start excluded)."""
    out: list[XZ] = []
    left, here = limit_m, start
    for point in points:
        step = math.dist(here, point)
        if step >= left:
            if left > 1e-6:
                t = left / step
                out.append((here[0] + t * (point[0] - here[0]), here[1] + t * (point[1] - here[1])))
            return out
        out.append(point)
        left -= step
        here = point
    return out


def is_target(instance: ObjectInstance, target: str) -> bool:
    return instance.label.strip().lower() == target.strip().lower()


def _xz(instance: ObjectInstance) -> tuple[float, float]:
    return instance.position[0], instance.position[2]


@dataclass
class _Commitment:
    """The frontier the robot is heading to, and whether it is getting closer."""

    frontier_id: int
    best_remaining_m: float
    odometer_at_best_m: float


class Navigator:
    """One episode's subgoal choice and planning (see the module docstring)."""

    def __init__(self, config: NavigatorConfig, policy: SubgoalPolicy, target: str, episode_id: str,
                 seed: int = 0) -> None:
        self.config, self.policy, self.target = config, policy, target
        self.episode_id, self.seed = episode_id, seed
        self.contacts: list[tuple[float, float]] = []
        self.excluded: set[int] = set()
        """Frontiers this navigator will not choose again (unreachable, abandoned, visited)."""
        self.history: list[int] = []
        """Frontier ids in the order they became the subgoal."""
        self.oscillations: dict[int, int] = {}
        self.commitment: _Commitment | None = None
        self.odometer_m = 0.0
        self.target_seen = False
        self.dismissed: list[tuple[float, float]] = []
        """Where detections of the target turned out false (not seen again from nearby)."""
        self._verifying: tuple[float, float] | None = None
        self._failed_looks: list[tuple[tuple[float, float], int]] = []
        """Unconfirmed targets and how many looks at them found nothing."""
        self.viewpoints_xz: list[tuple[float, float]] = []
        """Where the robot captured its viewpoints (lookouts keep away from them)."""
        self._state: MapState | None = None
        self.map_search: MapSearch | None = None
        """The map-based search of MRID's remembered places, while it lasts (`remember`)."""
        self.found_by: FoundBy | None = None
        """Which search was running when the target was first confirmed."""

    def remember(self, objects: list[RememberedObject], xz: tuple[float, float]) -> None:
        """MRID's confident answer: search the remembered places first (`map_search.py`)."""
        self.map_search = MapSearch.start(self.config, objects, xz)
        if self.map_search.searching:
            log.info("MRID remembers %d place(s) of %s; trying the nearest first", len(self.map_search.places) + 1,
                     self.target)

    # -- inputs from the episode loop -----------------------------------------------------------
    def add_contact(self, xz: tuple[float, float]) -> None:
        """A bumper contact: its cells stay occupied for the rest of the episode."""
        self.contacts.append((float(xz[0]), float(xz[1])))

    def drove(self, distance_m: float) -> None:
        self.odometer_m += distance_m

    def reached(self, subgoal: Subgoal, pose: RobotPose) -> bool:
        """Whether the robot is at `subgoal`; a reached frontier is done with (visited)."""
        done = math.dist((pose.x, pose.z), subgoal.goal_xz) <= self.config.goal_tolerance_m
        if done and subgoal.frontier_id is not None:
            self.excluded.add(subgoal.frontier_id)
            self.commitment = None
        return done

    # -- decisions ------------------------------------------------------------------------------
    def decide(self, state: MapState, pose: RobotPose) -> Decision:
        """The subgoal after integrating a viewpoint (or why the episode stops)."""
        self._state = state
        self.viewpoints_xz.append((pose.x, pose.z))
        self.excluded.update(state.unreachable)
        costmap, field_ = self._search(state, pose)
        if isinstance(field_, PlanningError):
            log.warning("cannot plan from the robot's cell: %s", field_.message)
            return Decision(stop="stuck")
        candidates, unreachable = self._candidates(state, costmap, field_, pose)
        self._check_verification([o for o in state.objects if is_target(o, self.target)])
        targets = [o for o in state.objects if is_target(o, self.target) and not self._dismissed(o)]
        confirmed = [o for o in targets if o.count >= self.config.target_min_detections]
        if targets:
            self.target_seen = True
        search = self.map_search
        if search is not None and search.searching:
            # While a remembered place is still to be looked at, a lone detection elsewhere (seen
            # once: a confusion, a false positive) does not outrank the memory's evidence: the
            # robot checks the place first; found empty, the detection counts again.
            supported = search.supports(confirmed)
            confirmed = [o for o in confirmed if o in supported or o.count >= 2]
        if confirmed:
            if self.found_by is None:
                self.found_by = "memory" if search is not None and search.searching else "lgr"
            if search is not None:
                confirmed = search.supports(confirmed) or confirmed
                search.stop()
            subgoal = self._target_subgoal(confirmed, costmap, field_)
            if subgoal is None:
                subgoal = self._approach(confirmed, candidates, costmap, field_)
            return Decision(subgoal=subgoal, stop=None if subgoal else "no_frontier", unreachable=unreachable)
        absent: list[int] = []
        if search is not None and search.searching:
            place = search.place_xz
            seen = in_sight(state.grid.to_numpy(), costmap.frame, (pose.x, pose.z), place, search.active.extent_m + 0.1)
            gone = search.look((pose.x, pose.z), targets, seen)
            if gone is not None:
                log.info("remembered %s %d not there: reporting it, %s", self.target, gone,
                         "next place" if search.searching else "searching with LGR")
                absent.append(gone)
            if search.look_again:
                here = costmap.cell(pose.x, pose.z)
                return Decision(subgoal=self._subgoal("recall", here, costmap, field_.path_to(here), None),
                                unreachable=unreachable, absent=absent)
            while search.searching:
                subgoal = self._recall_subgoal(search, candidates, costmap, field_)
                if subgoal is not None:
                    return Decision(subgoal=subgoal, unreachable=unreachable, absent=absent)
                log.info("remembered place (%.2f, %.2f) unreachable so far: giving it up", *search.place_xz)
                search.give_up()
        if targets:
            subgoal = self._verify_subgoal(targets, costmap, field_)
            if subgoal is not None:
                return Decision(subgoal=subgoal, unreachable=unreachable, absent=absent)
        rng = policy_rng(self.seed, self.episode_id, state.viewpoint)
        chosen, abandoned = self._choose(candidates, PolicyContext(state.ranking, rng))
        unreachable += abandoned
        if chosen is None:
            lookout = self._lookout(costmap, field_)
            return Decision(subgoal=lookout, stop=None if lookout else "no_frontier", unreachable=unreachable,
                            absent=absent)
        subgoal = self._subgoal("frontier", chosen.goal, costmap, field_.path_to(chosen.goal), chosen.frontier.id)
        return Decision(subgoal=subgoal, unreachable=unreachable, absent=absent)

    def _recall_subgoal(self, search: MapSearch, candidates: list[Candidate], costmap: CostMap,
                        field_: DistanceField) -> Subgoal | None:
        """To the lookout of the remembered place (`MapSearch.lookout_xz`); while no cell near
        it is reachable on the map, the frontier that best approaches it."""
        sighted = self._sighted_lookout(search, costmap, field_)
        if sighted is not None:
            search.sighted = costmap.world(sighted)
            return self._subgoal("recall", sighted, costmap, field_.path_to(sighted), None)
        x, z = search.lookout_xz
        lookout = ObjectInstance(id=search.as_instance().id, label=self.target, position=(x, 0.0, z), count=1,
                                 score=1.0, first_viewpoint=0, last_viewpoint=0)
        rows, cols = disk_cells(costmap.frame, x, z, LOOKOUT_RADIUS_M)
        if len(rows):
            costs = field_.dist[rows, cols]
            i = int(np.argmin(costs))
            if math.isfinite(costs[i]):
                goal = (int(rows[i]), int(cols[i]))
                return self._subgoal("recall", goal, costmap, field_.path_to(goal), None)
        return self._approach([lookout], candidates, costmap, field_)

    def _sighted_lookout(self, search: MapSearch, costmap: CostMap, field_: DistanceField) -> Cell | None:
        """The reachable cell nearest the robot between `memory_look_min_m` (plus the place's
        extent) and `memory_look_m` from the active place, from which the place is in sight on
        the map; None when none is (yet)."""
        assert search.active is not None
        place, extent = search.place_xz, search.active.extent_m
        rows, cols = disk_cells(costmap.frame, place[0], place[1], self.config.memory_look_m)
        if not len(rows):
            return None
        xs, zs = costmap.frame.to_world(rows, cols)
        costs = field_.dist[rows, cols]
        keep = np.isfinite(costs) & (np.hypot(xs - place[0], zs - place[1]) >= self.config.memory_look_min_m + extent)
        if not keep.any():
            return None
        assert self._state is not None
        grid = self._state.grid.to_numpy()
        candidates = np.flatnonzero(keep)
        seen = in_sight_from(grid, costmap.frame, np.stack([xs[candidates], zs[candidates]], axis=1), place,
                             extent + 0.1)
        if not seen.any():
            return None
        sighted = candidates[seen]
        i = sighted[int(np.argmin(costs[sighted]))]
        return int(rows[i]), int(cols[i])

    def replan(self, subgoal: Subgoal, pose: RobotPose) -> Decision:
        """After a bumper stop: the same goal from the new pose, around the new contact."""
        assert self._state is not None, "replan before decide"
        costmap = CostMap.build(self._state, self.config, (pose.x, pose.z), self.contacts)
        plan = GridPlanner(costmap.cost).plan(costmap.cell(pose.x, pose.z), subgoal.goal)
        if isinstance(plan, PlanningError):
            log.info("replan to %s failed: %s", subgoal.goal, plan.message)
            return self.give_up(subgoal)
        return Decision(subgoal=self._subgoal(subgoal.kind, subgoal.goal, costmap, plan, subgoal.frontier_id))

    def give_up(self, subgoal: Subgoal) -> Decision:
        """The subgoal cannot be reached (no plan, or too many bumper stops): abandon it."""
        if subgoal.frontier_id is None:
            return Decision()
        self.excluded.add(subgoal.frontier_id)
        self.commitment = None
        return Decision(unreachable=[subgoal.frontier_id])

    # -- internals ------------------------------------------------------------------------------
    def _search(self, state: MapState, pose: RobotPose) -> tuple[CostMap, DistanceField | PlanningError]:
        costmap = CostMap.build(state, self.config, (pose.x, pose.z), self.contacts)
        return costmap, GridPlanner(costmap.cost).distances_from(costmap.cell(pose.x, pose.z))

    def _candidates(self, state: MapState, costmap: CostMap, field_: DistanceField,
                    pose: RobotPose) -> tuple[list[Candidate], list[int]]:
        """Reachable frontiers (by id) and the ids of those newly found unreachable."""
        resolution = costmap.frame.resolution
        candidates, unreachable = [], []
        for frontier in sorted(state.frontiers, key=lambda f: f.id):
            if frontier.id in self.excluded:
                continue
            goal = tuple(frontier.representative)
            if not math.isfinite(field_.cost_to(goal)):
                goal = self._nearest_cell(frontier.cells.to_numpy(), field_)
            if goal is None:
                self.excluded.add(frontier.id)
                unreachable.append(frontier.id)
                continue
            goal_xz = costmap.world(goal)
            if math.dist(goal_xz, (pose.x, pose.z)) <= self.config.goal_tolerance_m:
                # The robot stands on it and has just looked: nothing more to see from there.
                self.excluded.add(frontier.id)
                continue
            candidates.append(Candidate(frontier, goal, goal_xz, field_.cost_to(goal) * resolution))
        return candidates, unreachable

    @staticmethod
    def _nearest_cell(cells: np.ndarray, field_: DistanceField) -> Cell | None:
        if cells.size == 0:
            return None
        cells = cells.reshape(-1, 2)
        rows, cols = field_.dist.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < rows) & (cells[:, 1] >= 0) & (cells[:, 1] < cols)
        cells = cells[inside]
        if len(cells) == 0:
            return None
        costs = field_.dist[cells[:, 0], cells[:, 1]]
        best = int(np.argmin(costs))
        return (int(cells[best, 0]), int(cells[best, 1])) if math.isfinite(costs[best]) else None

    def _choose(self, candidates: list[Candidate], context: PolicyContext) -> tuple[Candidate | None, list[int]]:
        abandoned: list[int] = []
        current = None
        if self.commitment is not None:
            current = next((c for c in candidates if c.frontier.id == self.commitment.frontier_id), None)
            if current is None:
                self.commitment = None  # explored, merged or removed by the mapper
            elif self._no_progress(current):
                log.info("no progress towards frontier %d over %.1f m; abandoning it",
                         current.frontier.id, self.config.progress_window_m)
                abandoned.append(current.frontier.id)
                self.excluded.add(current.frontier.id)
                candidates = [c for c in candidates if c is not current]
                current, self.commitment = None, None
        while True:
            chosen = self.policy.choose(candidates, context)
            if chosen is None or current is None or chosen.frontier.id == current.frontier.id:
                break
            mine, theirs = self.policy.utility(current), self.policy.utility(chosen)
            if mine is None or theirs is None or theirs <= mine + self.config.hysteresis * abs(mine):
                chosen = current  # keep the subgoal: the alternative is not clearly better
                break
            if self._oscillating(chosen.frontier.id):
                abandoned.append(chosen.frontier.id)
                self.excluded.add(chosen.frontier.id)
                candidates = [c for c in candidates if c is not chosen]
                continue
            break
        if chosen is not None and (self.commitment is None or self.commitment.frontier_id != chosen.frontier.id):
            self.history.append(chosen.frontier.id)
            self.commitment = _Commitment(chosen.frontier.id, chosen.distance_m, self.odometer_m)
        return chosen, abandoned

    def _oscillating(self, frontier_id: int) -> bool:
        """Switching back to the subgoal before last (A -> B -> A) is an oscillation; past the
        limit, that frontier is abandoned."""
        if len(self.history) >= 2 and self.history[-2] == frontier_id:
            self.oscillations[frontier_id] = self.oscillations.get(frontier_id, 0) + 1
            return self.oscillations[frontier_id] > self.config.oscillation_limit
        return False

    def _no_progress(self, current: Candidate) -> bool:
        commitment = self.commitment
        assert commitment is not None
        if current.distance_m < commitment.best_remaining_m - self.config.goal_tolerance_m:
            commitment.best_remaining_m = current.distance_m
            commitment.odometer_at_best_m = self.odometer_m
            return False
        return self.odometer_m - commitment.odometer_at_best_m > self.config.progress_window_m

    def _target_subgoal(self, targets: list[ObjectInstance], costmap: CostMap, field_: DistanceField) -> Subgoal | None:
        """The nearest reachable cell within the success distance (less the margin) of any
        detected instance of the target."""
        radius = self.config.success_distance_m - self.config.target_margin_m
        best: tuple[float, Cell] | None = None
        for instance in targets:
            rows, cols = disk_cells(costmap.frame, instance.position[0], instance.position[2], radius)
            if len(rows) == 0:
                continue
            costs = field_.dist[rows, cols]
            i = int(np.argmin(costs))
            if math.isfinite(costs[i]) and (best is None or costs[i] < best[0]):
                best = (float(costs[i]), (int(rows[i]), int(cols[i])))
        if best is None:
            return None
        return self._subgoal("target", best[1], costmap, field_.path_to(best[1]), None)

    def _dismissed(self, instance: ObjectInstance) -> bool:
        return any(math.dist(_xz(instance), xz) < self.config.goal_tolerance_m for xz in self.dismissed)

    def _looks_failed(self, xz: tuple[float, float]) -> int:
        near = self.config.success_distance_m
        return max((n for where, n in self._failed_looks if math.dist(where, xz) < near), default=0)

    def _check_verification(self, targets: list[ObjectInstance]) -> None:
        """After a verification viewpoint: a target not detected again there has failed one more
        look; after the last, it is dismissed."""
        if self._verifying is None:
            return
        looked_at, self._verifying = self._verifying, None
        near = self.config.success_distance_m
        confirmed = [o for o in targets if o.count >= self.config.target_min_detections]
        if any(math.dist(_xz(o), looked_at) < near for o in confirmed):
            return
        failed = self._looks_failed(looked_at) + 1
        self._failed_looks.append((looked_at, failed))
        if failed >= len(self.config.verify_distances_m):
            log.info("target at (%.2f, %.2f) not seen again from nearby: dismissed", *looked_at)
            self.dismissed.extend(_xz(o) for o in targets if math.dist(_xz(o), looked_at) < near)

    def _verify_subgoal(self, targets: list[ObjectInstance], costmap: CostMap, field_: DistanceField) -> Subgoal | None:
        """A target seen fewer than `target_min_detections` times: drive towards it, but capture
        the next viewpoint at the next of `verify_distances_m`, where it should be seen again
        (not right next to it: a low object falls below the camera's view). Already that close:
        believe it."""
        subgoal = self._target_subgoal(targets, costmap, field_)
        if subgoal is None:
            return None
        instance = min(targets, key=lambda o: math.dist(_xz(o), subgoal.goal_xz))
        distance = self.config.verify_distances_m[self._looks_failed(_xz(instance))]
        xs, zs = costmap.frame.to_world(subgoal.path.cells[:, 0], subgoal.path.cells[:, 1])
        close = np.flatnonzero(np.hypot(xs - instance.position[0], zs - instance.position[2]) <= distance)
        if len(close) == 0 or close[0] == 0:
            if self.found_by is None:  # believed at once: the search running now found it
                search = self.map_search
                self.found_by = "memory" if search is not None and search.searching else "lgr"
            return subgoal
        self._verifying = _xz(instance)
        # A prefix of a shortest path is the shortest path to its end: same field, same cells.
        goal = (int(subgoal.path.cells[close[0], 0]), int(subgoal.path.cells[close[0], 1]))
        return self._subgoal("verify", goal, costmap, field_.path_to(goal), None)

    def _lookout(self, costmap: CostMap, field_: DistanceField) -> Subgoal | None:
        """The nearest reachable cell at least `lookout_spacing_m` from every viewpoint so far,
        or None (off, or the whole reachable map is that close to where the robot looked)."""
        spacing = self.config.lookout_spacing_m
        if spacing is None:
            return None
        rows, cols = np.nonzero(np.isfinite(field_.dist))
        xs, zs = costmap.frame.to_world(rows, cols)
        away = np.ones(len(rows), dtype=bool)
        for x, z in self.viewpoints_xz:
            away &= np.hypot(xs - x, zs - z) >= spacing
        if not away.any():
            return None
        rows, cols = rows[away], cols[away]
        best = int(np.argmin(field_.dist[rows, cols]))
        goal = (int(rows[best]), int(cols[best]))
        log.info("no frontier left: looking again from (%.2f, %.2f)", *costmap.world(goal))
        return self._subgoal("lookout", goal, costmap, field_.path_to(goal), None)

    def _approach(self, targets: list[ObjectInstance], candidates: list[Candidate], costmap: CostMap,
                  field_: DistanceField) -> Subgoal | None:
        """The target is seen but no cell near it is reachable yet: the frontier minimising
        path length plus the straight distance left from it to the nearest instance."""
        def left(c: Candidate) -> float:
            return min(math.dist(c.goal_xz, (o.position[0], o.position[2])) for o in targets)

        chosen = min(candidates, key=lambda c: (c.distance_m + left(c), c.frontier.id), default=None)
        if chosen is None:
            return None
        return self._subgoal("approach", chosen.goal, costmap, field_.path_to(chosen.goal), chosen.frontier.id)

    def _subgoal(self, kind: SubgoalKind, goal: Cell, costmap: CostMap, path: Path | PlanningError,
                 frontier_id: int | None) -> Subgoal:
        assert isinstance(path, Path), "goals come from a field where they are reachable"
        kept = simplify(costmap.cost, path.cells)[1:]
        waypoints = [costmap.world((int(r), int(c))) for r, c in kept]
        return Subgoal(kind, goal, costmap.world(goal), path, waypoints, frontier_id)
