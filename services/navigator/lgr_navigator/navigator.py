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

Each concern lives in its own module and the `Navigator` only orders them: `reach.py` (planning
on this viewpoint's cost map), `target_belief.py` (which detections are the target; their
verification), `commitment.py` (hysteresis, oscillation, progress), `lookouts.py`, and
`map_search.py` (MRID's remembered places).
"""

from __future__ import annotations

import logging
import math
import zlib
from dataclasses import dataclass, field

import numpy as np

from lgr_common.errors import PlanningError
from lgr_common.messages import FoundBy, MapState, ObjectInstance, RememberedObject, RobotPose
from lgr_common.messages.navigation import StopReason

from lgr_navigator.commitment import SubgoalCommitment
from lgr_navigator.config import NavigatorConfig
from lgr_navigator.costmap import CostMap, disk_cells
from lgr_navigator.lookouts import Lookouts
from lgr_navigator.map_search import LOOKOUT_RADIUS_M, MapSearch, in_sight, in_sight_from
from lgr_navigator.planning import Cell, GridPlanner
from lgr_navigator.policies import PolicyContext, ReachableFrontier, SubgoalPolicy
from lgr_navigator.reach import XZ, ReachMap, Subgoal, SubgoalKind, subgoal_along
from lgr_navigator.target_belief import TargetBelief, is_target, xz_of

__all__ = ["XZ", "Decision", "Navigator", "Subgoal", "SubgoalKind", "is_target", "policy_rng", "truncate"]

log = logging.getLogger(__name__)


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


class Navigator:
    """One episode's subgoal choice and planning (see the module docstring)."""

    def __init__(self, config: NavigatorConfig, policy: SubgoalPolicy, target: str, episode_id: str,
                 seed: int = 0) -> None:
        self.config, self.policy, self.target = config, policy, target
        self.episode_id, self.seed = episode_id, seed
        self.contacts: list[XZ] = []
        self.belief = TargetBelief(config, target)
        self.commitment = SubgoalCommitment(config, policy)
        self.lookouts = Lookouts(config.lookout_spacing_m)
        self.map_search: MapSearch | None = None
        """The map-based search of MRID's remembered places, while it lasts (`remember`)."""
        self._state: MapState | None = None

    @property
    def target_seen(self) -> bool:
        return self.belief.seen

    @property
    def found_by(self) -> FoundBy | None:
        """Which search was running when the target was first confirmed."""
        return self.belief.found_by

    @property
    def dismissed(self) -> list[XZ]:
        return self.belief.dismissed

    def remember(self, objects: list[RememberedObject], xz: XZ) -> None:
        """MRID's confident answer: search the remembered places first (`map_search.py`)."""
        self.map_search = MapSearch.start(self.config, objects, xz)
        if self.map_search.searching:
            log.info("MRID remembers %d place(s) of %s; trying the nearest first", len(self.map_search.places) + 1,
                     self.target)

    # -- inputs from the episode loop -----------------------------------------------------------
    def add_contact(self, xz: XZ) -> None:
        """A bumper contact: its cells stay occupied for the rest of the episode."""
        self.contacts.append((float(xz[0]), float(xz[1])))

    def drove(self, distance_m: float) -> None:
        self.commitment.drove(distance_m)

    def reached(self, subgoal: Subgoal, pose: RobotPose) -> bool:
        """Whether the robot is at `subgoal` (changes nothing: see `arrived`)."""
        return math.dist((pose.x, pose.z), subgoal.goal_xz) <= self.config.goal_tolerance_m

    def arrived(self, subgoal: Subgoal) -> None:
        """The robot reached `subgoal`: a reached frontier is done with (visited)."""
        if subgoal.frontier_id is not None:
            self.commitment.release(subgoal.frontier_id)

    # -- decisions ------------------------------------------------------------------------------
    def decide(self, state: MapState, pose: RobotPose) -> Decision:
        """The subgoal after integrating a viewpoint (or why the episode stops)."""
        self._state = state
        here = (pose.x, pose.z)
        self.lookouts.looked_from(here)
        self.commitment.exclude(state.unreachable)
        reach = ReachMap.build(state, self.config, here, self.contacts)
        if isinstance(reach, PlanningError):
            log.warning("cannot plan from the robot's cell: %s", reach.message)
            return Decision(stop="stuck")
        goals = reach.frontier_goals(state.frontiers, self.commitment.excluded, here, self.config.goal_tolerance_m)
        self.commitment.exclude(goals.unreachable + goals.stood_on)
        candidates, unreachable = goals.reachable, list(goals.unreachable)
        targets = self.belief.observe(state.objects)
        confirmed = self.belief.confirmed(targets)
        search = self.map_search
        if search is not None and search.searching:
            # While a remembered place is still to be looked at, a lone detection elsewhere (seen
            # once: a confusion, a false positive) does not outrank the memory's evidence: the
            # robot checks the place first; found empty, the detection counts again.
            supported = search.supports(confirmed)
            confirmed = [o for o in confirmed if o in supported or o.count >= 2]
        if confirmed:
            self.belief.confirm("memory" if search is not None and search.searching else "lgr")
            if search is not None:
                confirmed = search.supports(confirmed) or confirmed
                search.stop()
            subgoal = self._target_subgoal(confirmed, reach)
            if subgoal is None:
                subgoal = reach.approach([xz_of(o) for o in confirmed], candidates)
            return Decision(subgoal=subgoal, stop=None if subgoal else "no_frontier", unreachable=unreachable)
        absent: list[int] = []
        if search is not None and search.searching:
            place = search.place_xz
            seen = in_sight(state.grid.to_numpy(), reach.costmap.frame, here, place, search.active.extent_m + 0.1)
            gone = search.look(here, targets, seen)
            if gone is not None:
                log.info("remembered %s %d not there: reporting it, %s", self.target, gone,
                         "next place" if search.searching else "searching with LGR")
                absent.append(gone)
            if search.look_again:
                cell = reach.costmap.cell(pose.x, pose.z)
                return Decision(subgoal=reach.subgoal("recall", cell), unreachable=unreachable, absent=absent)
            while search.searching:
                subgoal = self._recall_subgoal(search, candidates, reach)
                if subgoal is not None:
                    return Decision(subgoal=subgoal, unreachable=unreachable, absent=absent)
                log.info("remembered place (%.2f, %.2f) unreachable so far: giving it up", *search.place_xz)
                search.give_up()
        if targets:
            subgoal = self._verify_subgoal(targets, reach)
            if subgoal is not None:
                return Decision(subgoal=subgoal, unreachable=unreachable, absent=absent)
        rng = policy_rng(self.seed, self.episode_id, state.viewpoint)
        chosen, abandoned = self.commitment.choose(candidates, PolicyContext(state.ranking, rng))
        unreachable += abandoned
        if chosen is None:
            lookout = self._lookout(reach)
            return Decision(subgoal=lookout, stop=None if lookout else "no_frontier", unreachable=unreachable,
                            absent=absent)
        return Decision(subgoal=reach.subgoal("frontier", chosen.goal, chosen.frontier.id), unreachable=unreachable,
                        absent=absent)

    def replan(self, subgoal: Subgoal, pose: RobotPose) -> Decision:
        """After a bumper stop: the same goal from the new pose, around the new contact."""
        assert self._state is not None, "replan before decide"
        costmap = CostMap.build(self._state, self.config, (pose.x, pose.z), self.contacts)
        plan = GridPlanner(costmap.cost).plan(costmap.cell(pose.x, pose.z), subgoal.goal)
        if isinstance(plan, PlanningError):
            log.info("replan to %s failed: %s", subgoal.goal, plan.message)
            return self.give_up(subgoal)
        return Decision(subgoal=subgoal_along(costmap, subgoal.kind, subgoal.goal, plan, subgoal.frontier_id))

    def give_up(self, subgoal: Subgoal) -> Decision:
        """The subgoal cannot be reached (no plan, or too many bumper stops): abandon it."""
        if subgoal.frontier_id is None:
            return Decision()
        self.commitment.release(subgoal.frontier_id)
        return Decision(unreachable=[subgoal.frontier_id])

    # -- subgoals of each kind --------------------------------------------------------------------
    def _target_subgoal(self, targets: list[ObjectInstance], reach: ReachMap) -> Subgoal | None:
        """The nearest reachable cell within the success distance (less the margin) of any
        detected instance of the target."""
        radius = self.config.success_distance_m - self.config.target_margin_m
        goal = reach.nearest_within([xz_of(o) for o in targets], radius)
        return None if goal is None else reach.subgoal("target", goal)

    def _verify_subgoal(self, targets: list[ObjectInstance], reach: ReachMap) -> Subgoal | None:
        """A target seen fewer than `target_min_detections` times: drive towards it, but capture
        the next viewpoint at the next of `verify_distances_m`, where it should be seen again
        (not right next to it: a low object falls below the camera's view). Already that close:
        believe it."""
        subgoal = self._target_subgoal(targets, reach)
        if subgoal is None:
            return None
        instance = min(targets, key=lambda o: math.dist(xz_of(o), subgoal.goal_xz))
        short = reach.stop_within(subgoal, xz_of(instance), self.belief.verify_distance_m(instance))
        if short is None:
            if self.belief.found_by is None:  # believed at once: the search running now found it
                search = self.map_search
                self.belief.confirm("memory" if search is not None and search.searching else "lgr")
            return subgoal
        self.belief.verify_at(xz_of(instance))
        return short

    def _recall_subgoal(self, search: MapSearch, candidates: list[ReachableFrontier],
                        reach: ReachMap) -> Subgoal | None:
        """To the lookout of the remembered place (`MapSearch.lookout_xz`); while no cell near
        it is reachable on the map, the frontier that best approaches it."""
        sighted = self._sighted_lookout(search, reach)
        if sighted is not None:
            search.sighted = reach.costmap.world(sighted)
            return reach.subgoal("recall", sighted)
        lookout = search.lookout_xz
        goal = reach.nearest_within([lookout], LOOKOUT_RADIUS_M)
        if goal is not None:
            return reach.subgoal("recall", goal)
        return reach.approach([lookout], candidates)

    def _sighted_lookout(self, search: MapSearch, reach: ReachMap) -> Cell | None:
        """The reachable cell nearest the robot between `memory_look_min_m` (plus the place's
        extent) and `memory_look_m` from the active place, from which the place is in sight on
        the map; None when none is (yet)."""
        assert search.active is not None
        place, extent = search.place_xz, search.active.extent_m
        frame = reach.costmap.frame
        rows, cols = disk_cells(frame, place[0], place[1], self.config.memory_look_m)
        if not len(rows):
            return None
        xs, zs = frame.to_world(rows, cols)
        costs = reach.distances.dist[rows, cols]
        keep = np.isfinite(costs) & (np.hypot(xs - place[0], zs - place[1]) >= self.config.memory_look_min_m + extent)
        if not keep.any():
            return None
        assert self._state is not None
        grid = self._state.grid.to_numpy()
        candidates = np.flatnonzero(keep)
        seen = in_sight_from(grid, frame, np.stack([xs[candidates], zs[candidates]], axis=1), place,
                             extent + 0.1)
        if not seen.any():
            return None
        sighted = candidates[seen]
        i = sighted[int(np.argmin(costs[sighted]))]
        return int(rows[i]), int(cols[i])

    def _lookout(self, reach: ReachMap) -> Subgoal | None:
        goal = self.lookouts.goal(reach)
        if goal is None:
            return None
        log.info("no frontier left: looking again from (%.2f, %.2f)", *reach.costmap.world(goal))
        return reach.subgoal("lookout", goal)
