"""The navigator's decisions for one episode, pure and synchronous: from a map state and a pose
to the next subgoal, its path and its waypoints (the episode loop in `episode.py` does the I/O).

Per viewpoint it builds one `Viewpoint` (the cost map: inflated grid plus the bumper contacts
seen in this episode; one Dijkstra from the robot; the reachable frontiers; the target's
detections) and asks its subgoal sources in order (`sources.py`), the first that proposes wins:
1. the target, once it is in the object memory: the nearest reachable cell within the success
   distance of a detected instance (or, when none is reachable yet, the frontier that best
   approaches it);
2. MRID's remembered places of the target, when it has a confident answer, nearest first;
3. a target detected only once is first looked at again from a couple of metres away, and
   dismissed when it is not seen again (detectors have false positives);
4. the subgoal policy's pick among the reachable frontiers, keeping the current subgoal unless
   the new one is clearly better (hysteresis) and abandoning subgoals the robot oscillates to and
   from, or drives towards without getting closer;
5. when no frontier is left, a lookout: the nearest reachable place away from every viewpoint so
   far (detectors miss things); the episode stops only when there is none.
Frontiers it cannot reach are returned in `Decision.unreachable`, for the mapper.

Each concern lives in its own module and the `Navigator` only orders them: `sources.py` (the
sources, in order), `reach.py` (planning on this viewpoint's cost map), `target_belief.py`
(which detections are the target; their verification), `commitment.py` (hysteresis,
oscillation, progress), `lookouts.py`, `map_search.py` (MRID's remembered places), and
`vocabulary.py` (the words they share: `XZ`, `Cell`, `Subgoal`, `Decision`, …).
"""

from __future__ import annotations

import logging
import math

from lgr_common.errors import PlanningError
from lgr_common.messages import FoundBy, MapState, RememberedObject, RobotPose

from lgr_navigator.commitment import SubgoalCommitment
from lgr_navigator.config import NavigatorConfig
from lgr_navigator.costmap import CostMap
from lgr_navigator.lookouts import Lookouts
from lgr_navigator.map_search import MapSearch
from lgr_navigator.planning import GridPlanner
from lgr_navigator.policies import SubgoalPolicy
from lgr_navigator.reach import ReachMap, subgoal_along
from lgr_navigator.sources import (
    FrontierSource,
    LookoutSource,
    MemorySource,
    SubgoalSource,
    TargetSource,
    VerificationSource,
    Viewpoint,
    policy_rng,
)
from lgr_navigator.target_belief import TargetBelief, is_target
from lgr_navigator.vocabulary import XZ, Decision, Subgoal, SubgoalKind

__all__ = ["XZ", "Decision", "Navigator", "Subgoal", "SubgoalKind", "is_target", "policy_rng", "truncate"]

log = logging.getLogger(__name__)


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
        self.memory = MemorySource(config, target)
        self.sources: list[SubgoalSource] = [
            TargetSource(config, self.belief, self.memory),
            self.memory,
            VerificationSource(config, self.belief, self.memory),
            FrontierSource(self.commitment, seed, episode_id),
            LookoutSource(self.lookouts),
        ]
        """Asked in this order; the first to propose decides (a stop too)."""

    @property
    def map_search(self) -> MapSearch | None:
        """The map-based search of MRID's remembered places, while it lasts (`remember`)."""
        return self.memory.search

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
        search = self.memory.search = MapSearch.start(self.config, objects, xz)
        if search.searching:
            log.info("MRID remembers %d place(s) of %s; trying the nearest first", len(search.places) + 1,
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
        here = (pose.x, pose.z)
        self.lookouts.looked_from(here)
        self.commitment.exclude(state.unreachable)
        reach = ReachMap.build(state, self.config, here, self.contacts)
        if isinstance(reach, PlanningError):
            log.warning("cannot plan from the robot's cell: %s", reach.message)
            return Decision(stop="stuck")
        goals = reach.frontier_goals(state.frontiers, self.commitment.excluded, here, self.config.goal_tolerance_m)
        self.commitment.exclude(goals.unreachable + goals.stood_on)
        view = Viewpoint(state, pose, reach, goals.reachable, self.belief.observe(state.objects),
                         unreachable=list(goals.unreachable))
        for source in self.sources:
            proposal = source.propose(view)
            if proposal is not None:
                return view.decision(proposal)
        return view.decision("no_frontier")

    def replan(self, state: MapState, subgoal: Subgoal, pose: RobotPose) -> Decision:
        """After a bumper stop: the same goal from the new pose, on the viewpoint's map (`state`,
        the one `decide` was given) around the new contact."""
        costmap = CostMap.build(state, self.config, (pose.x, pose.z), self.contacts)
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
