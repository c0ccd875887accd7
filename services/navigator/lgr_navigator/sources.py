"""Where a viewpoint's subgoal comes from: an ordered list of sources, each a small object that
proposes a subgoal (or a stop) or passes to the next, as Nav2's behaviour trees fall back from
one recovery to the next, written as data (`Navigator.sources`):

1. `TargetSource`: the target is in the object memory (confirmed): drive to it;
2. `MemorySource`: MRID's remembered places (`map_search.py`), nearest first, while one is left;
3. `VerificationSource`: a target seen fewer than `target_min_detections` times: look again;
4. `FrontierSource`: the subgoal policy's frontier (hysteresis and abandonment in `commitment.py`);
5. `LookoutSource`: no frontier left: look again from a place away from every viewpoint so far.

Every source reads one `Viewpoint`: the map state, the pose, the reach map, the reachable
frontiers and the target's detections of this viewpoint, built once by `Navigator.decide`; what
they find unreachable or absent on the way goes into it, for the `Decision`.
"""

from __future__ import annotations

import logging
import math
import zlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np

from lgr_common.messages import MapState, ObjectInstance, RobotPose
from lgr_common.messages.navigation import StopReason

from lgr_navigator.commitment import SubgoalCommitment
from lgr_navigator.config import NavigatorConfig
from lgr_navigator.lookouts import Lookouts
from lgr_navigator.map_search import LOOKOUT_RADIUS_M, MapSearch, in_sight
from lgr_navigator.policies import PolicyContext
from lgr_navigator.reach import ReachMap
from lgr_navigator.target_belief import TargetBelief, xz_of
from lgr_navigator.vocabulary import XZ, Decision, ReachableFrontier, Subgoal

log = logging.getLogger(__name__)

Proposal = Subgoal | StopReason
"""A subgoal, or why the episode stops (a source that has the say but no subgoal)."""


@dataclass
class Viewpoint:
    """What one decision is made of, built once per viewpoint."""

    state: MapState
    pose: RobotPose
    reach: ReachMap
    candidates: list[ReachableFrontier]
    """The reachable frontiers, by id."""
    targets: list[ObjectInstance]
    """The detections taken for the target (`TargetBelief.observe`)."""
    unreachable: list[int] = field(default_factory=list)
    """Frontier ids found unreachable or abandoned while deciding (for the mapper)."""
    absent: list[int] = field(default_factory=list)
    """Remembered places found empty while deciding (for MRID)."""

    @property
    def here(self) -> XZ:
        return self.pose.x, self.pose.z

    @cached_property
    def grid(self) -> np.ndarray:
        """The map's occupancy grid, decoded once (the line-of-sight checks read it)."""
        return self.state.grid.to_numpy()

    def decision(self, proposal: Proposal) -> Decision:
        subgoal, stop = (None, proposal) if isinstance(proposal, str) else (proposal, None)
        return Decision(subgoal=subgoal, stop=stop, unreachable=self.unreachable, absent=self.absent)


class SubgoalSource(Protocol):
    def propose(self, view: Viewpoint) -> Proposal | None:
        """A subgoal or a stop, or None to pass to the next source."""
        ...


def policy_rng(seed: int, episode_id: str, viewpoint: int) -> np.random.Generator:
    """The policy's generator for one viewpoint: a stable hash, never Python's `hash()`."""
    return np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(episode_id.encode()), viewpoint])


def target_subgoal(config: NavigatorConfig, targets: list[ObjectInstance], reach: ReachMap) -> Subgoal | None:
    """The nearest reachable cell within the success distance (less the margin) of any detected
    instance of the target."""
    goal = reach.nearest_within([xz_of(o) for o in targets], config.success_distance_m - config.target_margin_m)
    return None if goal is None else reach.subgoal("target", goal)


class MemorySource:
    """MRID's remembered places of the target (`MapSearch`, set by `Navigator.remember`): the
    robot looks at each from a lookout, nearest first, and reports the empty ones."""

    def __init__(self, config: NavigatorConfig, target: str) -> None:
        self.config, self.target = config, target
        self.search: MapSearch | None = None

    @property
    def searching(self) -> MapSearch | None:
        """The search while a remembered place is still to be looked at."""
        return self.search if self.search is not None and self.search.searching else None

    def propose(self, view: Viewpoint) -> Proposal | None:
        search = self.searching
        if search is None:
            return None
        seen = in_sight(view.grid, view.reach.costmap.frame, view.here, search.place_xz, search.active.extent_m + 0.1)
        gone = search.look(view.here, view.targets, seen)
        if gone is not None:
            log.info("remembered %s %d not there: reporting it, %s", self.target, gone,
                     "next place" if search.searching else "searching with LGR")
            view.absent.append(gone)
        if search.look_again:
            return view.reach.subgoal("recall", view.reach.costmap.cell(view.pose.x, view.pose.z))
        while search.searching:
            subgoal = self._recall(search, view)
            if subgoal is not None:
                return subgoal
            log.info("remembered place (%.2f, %.2f) unreachable so far: giving it up", *search.place_xz)
            search.give_up()
        return None

    def _recall(self, search: MapSearch, view: Viewpoint) -> Subgoal | None:
        """To the lookout of the remembered place: the nearest reachable cell from which it is in
        sight (`ReachMap.nearest_in_sight`), else one near `MapSearch.lookout_xz`; while no cell
        near it is reachable on the map, the frontier that best approaches it."""
        reach = view.reach
        assert search.active is not None
        sighted = reach.nearest_in_sight(search.place_xz, search.active.extent_m, self.config.memory_look_min_m,
                                         self.config.memory_look_m, view.grid)
        if sighted is not None:
            search.sighted = reach.costmap.world(sighted)
            return reach.subgoal("recall", sighted)
        lookout = search.lookout_xz
        goal = reach.nearest_within([lookout], LOOKOUT_RADIUS_M)
        if goal is not None:
            return reach.subgoal("recall", goal)
        return reach.approach([lookout], view.candidates)


class TargetSource:
    """The target is confirmed (seen often enough, `TargetBelief`): drive to it, or, while no cell
    near it is reachable, to the frontier that best approaches it; with neither, stop."""

    def __init__(self, config: NavigatorConfig, belief: TargetBelief, memory: MemorySource) -> None:
        self.config, self.belief, self.memory = config, belief, memory

    def propose(self, view: Viewpoint) -> Proposal | None:
        confirmed = self.belief.confirmed(view.targets)
        searching = self.memory.searching
        if searching is not None:
            # While a remembered place is still to be looked at, a lone detection elsewhere (seen
            # once: a confusion, a false positive) does not outrank the memory's evidence: the
            # robot checks the place first; found empty, the detection counts again.
            supported = searching.supports(confirmed)
            confirmed = [o for o in confirmed if o in supported or o.count >= 2]
        if not confirmed:
            return None
        self.belief.confirm("memory" if searching is not None else "lgr")
        search = self.memory.search
        if search is not None:
            confirmed = search.supports(confirmed) or confirmed
            search.stop()
        subgoal = target_subgoal(self.config, confirmed, view.reach)
        if subgoal is None:
            subgoal = view.reach.approach([xz_of(o) for o in confirmed], view.candidates)
        return subgoal if subgoal is not None else "no_frontier"


class VerificationSource:
    """A target seen fewer than `target_min_detections` times: drive towards it, but capture the
    next viewpoint at the next of `verify_distances_m`, where it should be seen again (not right
    next to it: a low object falls below the camera's view). Already that close: believe it."""

    def __init__(self, config: NavigatorConfig, belief: TargetBelief, memory: MemorySource) -> None:
        self.config, self.belief, self.memory = config, belief, memory

    def propose(self, view: Viewpoint) -> Proposal | None:
        if not view.targets:
            return None
        subgoal = target_subgoal(self.config, view.targets, view.reach)
        if subgoal is None:
            return None
        instance = min(view.targets, key=lambda o: math.dist(xz_of(o), subgoal.goal_xz))
        short = view.reach.stop_within(subgoal, xz_of(instance), self.belief.verify_distance_m(instance))
        if short is None:
            if self.belief.found_by is None:  # believed at once: the search running now found it
                self.belief.confirm("memory" if self.memory.searching is not None else "lgr")
            return subgoal
        self.belief.verify_at(xz_of(instance))
        return short


class FrontierSource:
    """The subgoal policy's choice among the reachable frontiers, kept or abandoned by the
    commitment (hysteresis, oscillation, progress); passes when no frontier is left."""

    def __init__(self, commitment: SubgoalCommitment, seed: int, episode_id: str) -> None:
        self.commitment, self.seed, self.episode_id = commitment, seed, episode_id

    def propose(self, view: Viewpoint) -> Proposal | None:
        rng = policy_rng(self.seed, self.episode_id, view.state.viewpoint)
        chosen, abandoned = self.commitment.choose(view.candidates, PolicyContext(view.state.ranking, rng))
        view.unreachable += abandoned
        if chosen is None:
            return None
        return view.reach.subgoal("frontier", chosen.goal, chosen.frontier.id)


class LookoutSource:
    """No frontier left: the nearest reachable place away from every viewpoint so far
    (`Lookouts`: detectors miss things); passes when there is none."""

    def __init__(self, lookouts: Lookouts) -> None:
        self.lookouts = lookouts

    def propose(self, view: Viewpoint) -> Proposal | None:
        goal = self.lookouts.goal(view.reach)
        if goal is None:
            return None
        log.info("no frontier left: looking again from (%.2f, %.2f)", *view.reach.costmap.world(goal))
        return view.reach.subgoal("lookout", goal)
