"""Episode measures (DESIGN §7): plain functions of the finished episode, registered by name.

A measure takes the `EpisodeOutcome` (the navigator's `NavigateResult`, the simulator's
`JudgeResult`: ground truth of success, geodesic distance left, path length driven, l*; the wall
time; and any `notes` the backend observed, such as in-process ground truth) and returns one
value. `@measure(name, kind)` registers it in `MEASURES`, in the order results list them; the
evaluation's `EpisodeRecord` (`lgr eval`'s results) has one field per registered measure,
so a new metric is one decorated function. (These are episode measures; `lgr_common.metrics`
holds the services' Prometheus counters.)

    S        = 1 iff the navigator stopped by its own decision (stop_reason "target_reached")
               and the simulator judges the final pose within the success distance of an
               instance (Habitat ObjectNav; a budget, no_frontier, stuck or error ending fails
               wherever the robot stands)
    SPL      = S * l* / max(l, l*)
    soft SPL = max(0, 1 - d_T / d_0) * l* / max(l, l*)     (d_T: distance to success at the end,
                                                           d_0 = l*: at the start)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from lgr_common.messages import JudgeResult, NavigateResult


@dataclass(frozen=True)
class EpisodeOutcome:
    navigate: NavigateResult
    judge: JudgeResult
    wall_s: float
    notes: dict[str, Any] = field(default_factory=dict)
    """What the backend observed beyond the two results (in-process ground truth, by name); a
    measure that needs a note gives its `default` where the backend has none."""


@dataclass(frozen=True)
class Measure:
    name: str
    kind: Any
    """The type of its value (the record field's type)."""
    of: Callable[[EpisodeOutcome], Any]
    required: bool = True
    """False: the record field defaults to None (a measure not every episode has)."""


MEASURES: dict[str, Measure] = {}
"""Every measure by name, in the order results list them."""


def measure(name: str, kind: Any, required: bool = True) -> Callable[[Callable[[EpisodeOutcome], Any]],
                                                                      Callable[[EpisodeOutcome], Any]]:
    """Register a function of the finished episode as the measure `name` (a new metric: one
    decorated function)."""

    def register(of: Callable[[EpisodeOutcome], Any]) -> Callable[[EpisodeOutcome], Any]:
        if name in MEASURES:
            raise ValueError(f"measure {name!r} is registered twice")
        MEASURES[name] = Measure(name, kind, of, required)
        return of

    return register


def measure_episode(outcome: EpisodeOutcome, names: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Every named (default: registered) measure of one episode."""
    return {name: MEASURES[name].of(outcome) for name in (tuple(MEASURES) if names is None else names)}


TARGET_REACHED = "target_reached"


def succeeded(outcome: EpisodeOutcome) -> bool:
    """DESIGN §7: success needs the robot's own stop and the ground truth's yes."""
    return outcome.navigate.stop_reason == TARGET_REACHED and outcome.judge.success


def spl(success: bool, shortest_path_m: float, path_length_m: float) -> float:
    """The paper's SPL term of one episode: S * l* / max(l, l*)."""
    if not success:
        return 0.0
    longest = max(path_length_m, shortest_path_m)
    return 1.0 if longest <= 0 else shortest_path_m / longest


@measure("success", bool)
def _success(outcome: EpisodeOutcome) -> bool:
    return succeeded(outcome)


@measure("spl", float)
def _spl(outcome: EpisodeOutcome) -> float:
    judge = outcome.judge
    return spl(succeeded(outcome), judge.shortest_path_m, judge.path_length_m)


@measure("path_length_m", float)
def _path_length(outcome: EpisodeOutcome) -> float:
    return outcome.judge.path_length_m


@measure("shortest_path_m", float)
def _shortest_path(outcome: EpisodeOutcome) -> float:
    return outcome.judge.shortest_path_m


@measure("viewpoints", int)
def _viewpoints(outcome: EpisodeOutcome) -> int:
    return outcome.navigate.viewpoints


@measure("ranker_calls", int)
def _ranker_calls(outcome: EpisodeOutcome) -> int:
    return outcome.navigate.ranker_calls


@measure("wall_s", float)
def _wall(outcome: EpisodeOutcome) -> float:
    return round(outcome.wall_s, 3)


@measure("soft_spl", float)
def _soft_spl(outcome: EpisodeOutcome) -> float:
    judge = outcome.judge
    start = judge.shortest_path_m
    progress = 1.0 if start <= 0 else max(0.0, 1.0 - judge.distance_to_success_m / start)
    return progress * spl(True, start, judge.path_length_m)  # progress x the SPL's path efficiency


@measure("distance_to_success_m", float)
def _distance_to_success(outcome: EpisodeOutcome) -> float:
    return outcome.judge.distance_to_success_m


@measure("stop_reason", str)
def _stop_reason(outcome: EpisodeOutcome) -> str:
    return outcome.navigate.stop_reason


@measure("target_seen", bool)
def _target_seen(outcome: EpisodeOutcome) -> bool:
    return outcome.navigate.target_seen


@measure("bumps", int)
def _bumps(outcome: EpisodeOutcome) -> int:
    return outcome.navigate.bumps


@measure("error", str | None, required=False)
def _error(outcome: EpisodeOutcome) -> str | None:
    return outcome.navigate.error.message if outcome.navigate.error is not None else None


@measure("found_by", str | None, required=False)
def _found_by(outcome: EpisodeOutcome) -> str | None:
    """`memory` or `lgr`: which search found the target (None when the robot did not stop at it)."""
    return outcome.navigate.found_by
