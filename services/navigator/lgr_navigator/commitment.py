"""Subgoal commitment: which frontier the robot is heading to, and when it lets go of it.

The policy proposes a frontier at each viewpoint; the commitment keeps the current one unless
the proposal's utility is clearly higher (`hysteresis`), abandons a frontier the robot returns
to too often (A -> B -> A, past `oscillation_limit`) or drives towards for `progress_window_m`
without getting closer, and remembers the frontiers it will not choose again (unreachable,
abandoned, visited).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from lgr_navigator.config import NavigatorConfig
from lgr_navigator.policies import PolicyContext, SubgoalPolicy
from lgr_navigator.vocabulary import ReachableFrontier

log = logging.getLogger(__name__)


@dataclass
class _Progress:
    """The frontier the robot is heading to, and whether it is getting closer."""

    frontier_id: int
    best_remaining_m: float
    odometer_at_best_m: float


class SubgoalCommitment:
    def __init__(self, config: NavigatorConfig, policy: SubgoalPolicy) -> None:
        self.config, self.policy = config, policy
        self.excluded: set[int] = set()
        """Frontiers not to be chosen again (unreachable, abandoned, visited)."""
        self.history: list[int] = []
        """Frontier ids in the order they became the subgoal."""
        self.returns: dict[int, int] = {}
        """Per frontier, how often the robot switched back to it (A -> B -> A)."""
        self.current: _Progress | None = None
        self.odometer_m = 0.0

    # -- changes ------------------------------------------------------------------------------
    def drove(self, distance_m: float) -> None:
        self.odometer_m += distance_m

    def exclude(self, frontier_ids: list[int] | set[int]) -> None:
        self.excluded.update(frontier_ids)

    def release(self, frontier_id: int) -> None:
        """Done with `frontier_id` (visited, or given up): never chosen again."""
        self.excluded.add(frontier_id)
        self.current = None

    def choose(self, candidates: list[ReachableFrontier],
               context: PolicyContext) -> tuple[ReachableFrontier | None, list[int]]:
        """The subgoal among `candidates` and the frontiers abandoned on the way."""
        abandoned: list[int] = []
        current = None
        if self.current is not None:
            current = next((c for c in candidates if c.frontier.id == self.current.frontier_id), None)
            if current is None:
                self.current = None  # explored, merged or removed by the mapper
            else:
                self._track_progress(current)
                if self._no_progress():
                    log.info("no progress towards frontier %d over %.1f m; abandoning it",
                             current.frontier.id, self.config.progress_window_m)
                    abandoned.append(current.frontier.id)
                    self.excluded.add(current.frontier.id)
                    candidates = [c for c in candidates if c is not current]
                    current, self.current = None, None
        while True:
            chosen = self.policy.choose(candidates, context)
            if chosen is None or current is None or chosen.frontier.id == current.frontier.id:
                break
            if not self._clearly_better(chosen, current):
                chosen = current  # keep the subgoal: the alternative is not clearly better
                break
            self._count_return(chosen.frontier.id)
            if self._oscillating(chosen.frontier.id):
                abandoned.append(chosen.frontier.id)
                self.excluded.add(chosen.frontier.id)
                candidates = [c for c in candidates if c is not chosen]
                continue
            break
        if chosen is not None and (self.current is None or self.current.frontier_id != chosen.frontier.id):
            self.history.append(chosen.frontier.id)
            self.current = _Progress(chosen.frontier.id, chosen.distance_m, self.odometer_m)
        return chosen, abandoned

    def _track_progress(self, current: ReachableFrontier) -> None:
        """Closer (by more than the goal tolerance) than ever before: the progress window restarts."""
        assert self.current is not None
        if current.distance_m < self.current.best_remaining_m - self.config.goal_tolerance_m:
            self.current.best_remaining_m = current.distance_m
            self.current.odometer_at_best_m = self.odometer_m

    def _count_return(self, frontier_id: int) -> None:
        if self._is_return(frontier_id):
            self.returns[frontier_id] = self.returns.get(frontier_id, 0) + 1

    # -- questions (no change) ------------------------------------------------------------------
    def _clearly_better(self, chosen: ReachableFrontier, current: ReachableFrontier) -> bool:
        mine, theirs = self.policy.utility(current), self.policy.utility(chosen)
        return not (mine is None or theirs is None or theirs <= mine + self.config.hysteresis * abs(mine))

    def _is_return(self, frontier_id: int) -> bool:
        """Switching back to the subgoal before last (A -> B -> A)."""
        return len(self.history) >= 2 and self.history[-2] == frontier_id

    def _oscillating(self, frontier_id: int) -> bool:
        """A return past the limit: that frontier is abandoned."""
        return self._is_return(frontier_id) and self.returns.get(frontier_id, 0) > self.config.oscillation_limit

    def _no_progress(self) -> bool:
        assert self.current is not None
        return self.odometer_m - self.current.odometer_at_best_m > self.config.progress_window_m
