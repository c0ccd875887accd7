"""What a run of `lgr eval` is to run (`Plan`, typed: the executors never see the command line's
arguments) and the tasks it makes of the sampled episodes."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from lgr_common.messages import EpisodeSpec, EpisodesQuery, HouseRef

from lgr_eval.episodes.tasks import EpisodeTask

Episodes = dict[str, tuple[HouseRef, list[EpisodeSpec]]]
"""house id -> (house, its episodes)"""


@dataclass(frozen=True)
class RayOptions:
    """`--executor ray`: where and how the episodes run on a Ray cluster."""

    address: str | None = None
    """The cluster to join; None: RAY_ADDRESS, else a private one on this machine."""
    retries: int = 3
    """Runs of a task whose worker or node died."""
    task_timeout_s: float = 1800.0
    """Per episode, from submission: then it is cancelled and recorded as an error."""
    batch: int = 0
    """Episodes of one house per Ray task; 0: auto."""


@dataclass(frozen=True)
class Plan:
    """The episodes of a run and how to run them, checked (commands/eval.py builds it)."""

    houses: tuple[Path, ...]
    """House JSON files, each once, with distinct ids (their stems)."""
    episodes: int
    """Episodes per house."""
    policies: tuple[str, ...]
    """Variants, `POLICY[@RANKER][+NOISE]` (bounds/variants.py), each once."""
    seed: int
    out: Path
    checked_houses: frozenset[Path] = frozenset()
    """Houses of `--houses-from`: those that fail `lgr house check` are skipped, not fatal."""
    jobs: int = 1
    """Episodes at once: worker processes (in process) or robots (services)."""
    pictures: int = 2
    """Episodes per house and policy drawn as PNG."""
    max_viewpoints: int = 40
    max_distance_m: float = 200.0
    recycle_every: int = 0
    """Worker processes are replaced after this many episodes (0: never)."""
    episode_timeout_s: float = 900.0
    """`--jobs` > 1 in process: a worker still on one episode after this long is killed, and the
    episode run again like one whose worker died (`executors/pool.py`)."""
    ray: RayOptions | None = None
    """Set: the episodes run as Ray tasks (`--executor ray`)."""
    targets: tuple[str, ...] | None = None
    """ProcTHOR types the episodes' targets are drawn from (`--targets`); None: the sampler's
    default vocabulary (every target type the house holds reachably)."""
    min_geodesic_m: float = 3.0
    """Least geodesic start-target distance (`--min-geodesic`); 3.0 is the protocol's."""


def episodes_query(house: HouseRef, count: int, seed: int, targets: tuple[str, ...] | list[str] | None = None,
                   min_geodesic_m: float = 3.0) -> EpisodesQuery:
    """What the evaluator asks the simulator's sampler for a house: the episodes, each with its
    stratum (issue 32). The defaults are today's protocol: the same episodes, byte for byte."""
    return EpisodesQuery(house=house, count=count, seed=seed, targets=list(targets) if targets else None,
                         min_geodesic_m=min_geodesic_m, strata=True)


def house_ref(path: Path, inline: bool) -> HouseRef:
    """Inline JSON for services (they may run elsewhere), a path for this process."""
    if inline:
        return HouseRef(house_id=path.stem, house=json.loads(path.read_text()))
    return HouseRef(house_id=path.stem, path=str(path.resolve()))


def make_tasks(plan: Plan, episodes: Episodes) -> list[EpisodeTask]:
    """Episode-major order: every policy of an episode before the next episode, and episode i
    of every house before episode i + 1 of any, so a run cut short (then `--resume`d with
    fewer `--episodes`) is still the same episodes for every policy and balanced over houses."""
    tasks = []
    rounds = max((len(specs) for _, specs in episodes.values()), default=0)
    for index in range(rounds):
        for ref, specs in episodes.values():
            if index >= len(specs):
                continue
            spec = specs[index]
            for policy in plan.policies:
                picture = None
                if spec.index < plan.pictures:
                    picture = str(plan.out / "pictures" / f"{spec.episode_id}-{policy}.png")
                tasks.append(EpisodeTask(spec, ref, policy, plan.seed, plan.max_viewpoints, plan.max_distance_m,
                                         picture))
    return tasks


def collect(houses: list[HouseRef], results: Iterable) -> Episodes:
    """The sampler's answers (`EpisodesResult`, one per house, in order) as `Episodes`; the first
    error raises."""
    out = {}
    for house, result in zip(houses, results):
        result.raise_for_error()
        out[house.house_id] = (house, result.episodes)
    return out
