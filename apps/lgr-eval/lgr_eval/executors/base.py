"""The executor's protocol: `sample(plan)` the episodes of the plan's houses, then `run(plan,
tasks, progress)` them, then `aclose()`. What it reports goes into results.json's meta.

An executor decides where episodes run (this event loop, worker processes, a Ray cluster), never
what an episode is (episodes/runner.py) nor what a result says (results/). Every executor gives
the same records for the same plan (wall time aside): every seed comes from the episode.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from lgr_common.messages import HouseRef

from lgr_eval.episodes.houses import skip_failing
from lgr_eval.episodes.plan import Episodes, Plan, house_ref
from lgr_eval.episodes.progress import Progress
from lgr_eval.episodes.tasks import EpisodeTask


@dataclass
class Sampled:
    """The plan's episodes: the houses that run (in the plan's order), their episodes, and the
    houses skipped (`{"house", "problem"}`: a `--houses-from` house that fails the check)."""

    houses: list[Path]
    episodes: Episodes
    skipped: list[dict] = field(default_factory=list)


Sampler = Callable[[list[HouseRef], int, int, tuple[str, ...] | None, float], Awaitable[Episodes]]
"""`(houses, episodes per house, seed, targets, min geodesic m) -> Episodes`: the simulator's
episode sampler (`plan.episodes_query` is what it asks)."""


class Executor(Protocol):
    async def sample(self, plan: Plan) -> Sampled: ...

    async def run(self, plan: Plan, tasks: list[EpisodeTask], progress: Progress) -> dict:
        """Run every task, each record to `progress.update` as it is known; returns what the
        executor has to say for the meta (`{}`, `{"workers": ...}`, `{"ray": ...}`)."""
        ...

    async def aclose(self) -> None: ...


async def sample_here(plan: Plan, sampler: Sampler, inline: bool) -> Sampled:
    """Check the `--houses-from` houses here, then sample the others' episodes with `sampler`
    (houses inline for services that may run elsewhere, as paths for this process)."""
    houses, skipped = skip_failing(list(plan.houses), set(plan.checked_houses))
    refs = [house_ref(p, inline) for p in houses]
    return Sampled(houses, await sampler(refs, plan.episodes, plan.seed, plan.targets, plan.min_geodesic_m), skipped)
