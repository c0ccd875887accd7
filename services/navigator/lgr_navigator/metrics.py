"""Episode measures (DESIGN §7), habitat-lab style: each a small class with `reset`, `update`
and `get`, registered by name in `MEASURES`, so a new metric is one class.

A measure is reset at the start of an episode and updated with what the episode produced: the
navigator's `NavigateResult`, the simulator's `JudgeResult` (ground truth: success, geodesic
distance left, path length driven, l*) and the wall time.

    S        = 1 iff the navigator stopped by its own decision (stop_reason "target_reached")
               and the simulator judges the final pose within the success distance of an
               instance (Habitat ObjectNav; a budget, no_frontier, stuck or error ending fails
               wherever the robot stands)
    SPL      = S * l* / max(l, l*)
    soft SPL = max(0, 1 - d_T / d_0) * l* / max(l, l*)     (d_T: distance to success at the end,
                                                           d_0 = l*: at the start)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from lgr_common.messages import JudgeResult, NavigateResult


@dataclass(frozen=True)
class EpisodeOutcome:
    navigate: NavigateResult
    judge: JudgeResult
    wall_s: float


class Measure(Protocol):
    name: str

    def reset(self) -> None: ...
    def update(self, outcome: EpisodeOutcome) -> None: ...
    def get(self) -> float: ...


class _Value:
    """A measure holding one number per episode."""

    name = ""

    def __init__(self) -> None:
        self.value = 0.0

    def reset(self) -> None:
        self.value = 0.0

    def get(self) -> float:
        return self.value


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


class Success(_Value):
    name = "success"

    def update(self, outcome: EpisodeOutcome) -> None:
        self.value = 1.0 if succeeded(outcome) else 0.0


class Spl(_Value):
    name = "spl"

    def update(self, outcome: EpisodeOutcome) -> None:
        judge = outcome.judge
        self.value = spl(succeeded(outcome), judge.shortest_path_m, judge.path_length_m)


class SoftSpl(_Value):
    name = "soft_spl"

    def update(self, outcome: EpisodeOutcome) -> None:
        judge = outcome.judge
        start = judge.shortest_path_m
        progress = 1.0 if start <= 0 else max(0.0, 1.0 - judge.distance_to_success_m / start)
        longest = max(judge.path_length_m, start)
        self.value = progress * (1.0 if longest <= 0 else start / longest)


class DistanceToSuccess(_Value):
    name = "distance_to_success_m"

    def update(self, outcome: EpisodeOutcome) -> None:
        self.value = outcome.judge.distance_to_success_m


class PathLength(_Value):
    name = "path_length_m"

    def update(self, outcome: EpisodeOutcome) -> None:
        self.value = outcome.judge.path_length_m


class ShortestPath(_Value):
    name = "shortest_path_m"

    def update(self, outcome: EpisodeOutcome) -> None:
        self.value = outcome.judge.shortest_path_m


class Viewpoints(_Value):
    name = "viewpoints"

    def update(self, outcome: EpisodeOutcome) -> None:
        self.value = float(outcome.navigate.viewpoints)


class RankerCalls(_Value):
    name = "ranker_calls"

    def update(self, outcome: EpisodeOutcome) -> None:
        self.value = float(outcome.navigate.ranker_calls)


class WallTime(_Value):
    name = "wall_s"

    def update(self, outcome: EpisodeOutcome) -> None:
        self.value = outcome.wall_s


MEASURES: dict[str, type[Measure]] = {
    m.name: m for m in (Success, Spl, SoftSpl, DistanceToSuccess, PathLength, ShortestPath, Viewpoints,
                        RankerCalls, WallTime)
}
"""Every measure by name, in the order results list them."""


def measure(outcome: EpisodeOutcome, names: tuple[str, ...] = tuple(MEASURES)) -> dict[str, float]:
    """Every named measure of one episode."""
    values = {}
    for name in names:
        metric = MEASURES[name]()
        metric.reset()
        metric.update(outcome)
        values[name] = metric.get()
    return values
