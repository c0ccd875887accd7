"""One evaluation episode, whatever runs it: reset the simulator, let the navigator drive, judge
with the simulator's ground truth, measure.

A `Backend` is four calls for one robot id: `ServicesRobot` over the bus, which `--mode
services` drives over Zenoh and `--mode inprocess` over the LoopbackBus of the services it runs
in this process (`inprocess.StackRobot`, which adds what only the evaluation knows).
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import asdict, dataclass, field, make_dataclass
from pathlib import Path
from typing import Any, Protocol

from lgr_common.errors import ErrorCode, ErrorInfo
from lgr_common.messages import (
    EpisodeSpec,
    HouseRef,
    JudgeQuery,
    JudgeResult,
    MapState,
    NavigateCommand,
    NavigateResult,
    ResetCommand,
    ResetResult,
)
from lgr_navigator.measures import MEASURES, EpisodeOutcome, measure_episode

from lgr_cli.evaluation.variants import parse_variant
from lgr_cli.evaluation import near_target  # noqa: F401  (registers its measures before EpisodeRecord is built)

log = logging.getLogger(__name__)


class Backend(Protocol):
    robot_id: str

    async def reset(self, command: ResetCommand) -> ResetResult: ...
    async def navigate(self, command: NavigateCommand) -> NavigateResult: ...
    async def judge(self, query: JudgeQuery) -> JudgeResult: ...
    async def final_map(self, episode_id: str) -> MapState | None: ...


@dataclass(frozen=True)
class EpisodeTask:
    spec: EpisodeSpec
    house: HouseRef
    policy: str
    seed: int
    max_viewpoints: int = 40
    max_distance_m: float = 200.0
    picture: str | None = None
    """Where to draw the final map (a PNG path), for a sample of episodes."""
    site: str | None = None
    """The MRID site the episode runs in (`--sequence` with `--memory on`); None: no memory."""
    run: str = ""
    """Tells apart two runs of one episode by one policy (a sequence's query with memory off
    after its run with memory on): part of the episode id, not of the record."""

    @property
    def episode_id(self) -> str:
        # One id per (episode, policy, run): the services key the episode's map and random draws
        # by it (a retry after a lost service keeps it, and its target feedback starts a new map).
        return f"{self.spec.episode_id}-{self.policy}{self.run}"


def _to_json(self: Any) -> dict:
    return asdict(self)


def _failed(cls: type, task: EpisodeTask, error: str) -> Any:
    """An episode that could not be run at all (a crashed worker, a bug): the measures of an
    episode that ended in an error where it started, never judged (a failure on l*)."""
    spec = task.spec
    navigate = NavigateResult(episode_id=task.episode_id, policy=task.policy, stop_reason="error",
                              error=ErrorInfo(code=ErrorCode.INTERNAL, message=error))
    return cls(house=spec.house_id, episode=spec.episode_id, policy=task.policy, target=spec.target,
               **measure_episode(EpisodeOutcome(navigate, _unjudged(task), 0.0)))


def _record_class() -> type:
    """`EpisodeRecord`: the episode's names, then one field per registered measure
    (`lgr_navigator.measures.MEASURES`, in their order), then the sequence fields. A measure
    defined in the evaluation package registers when its module is imported: import it above,
    before this runs."""
    measured = [(m.name, m.kind) if m.required else (m.name, m.kind, field(default=None)) for m in MEASURES.values()]
    sequence = [("query_index", int | None, field(default=None)), ("sequence", int | None, field(default=None)),
                ("memory", bool | None, field(default=None)), ("robot", str | None, field(default=None)),
                ("moved", int | None, field(default=None)), ("memory_tries", int | None, field(default=None)),
                ("site_map_cells", int | None, field(default=None))]
    record = make_dataclass("EpisodeRecord", [("house", str), ("episode", str), ("policy", str), ("target", str),
                                              *measured, *sequence],
                            frozen=True, namespace={"to_json": _to_json, "failed": classmethod(_failed)})
    record.__module__, record.__doc__ = __name__, RECORD_DOC  # pickled by name (worker processes, Ray)
    return record


RECORD_DOC = """One line of results.json: the episode (house, episode, policy, target), every registered
measure (DESIGN §7: success, SPL, ...; why it stopped; `found_by`: `memory` or `lgr`, which search
found the target), and, set by `--sequence` runs (sequences.py, None otherwise), `query_index`
(1-based position of the query in its sequence), `sequence`, `memory`, `robot`, `moved`
(objects moved since the previous query of the sequence), `memory_tries` (remembered places the
map-based search tried; 0: MRID had no confident answer) and `site_map_cells` (known cells of the
site map the episode started from; 0: an empty grid)."""
EpisodeRecord = _record_class()


def _unjudged(task: EpisodeTask) -> JudgeResult:
    """The judgement of an episode never judged: the robot as far as at the start."""
    spec = task.spec
    return JudgeResult(episode_id=task.episode_id, shortest_path_m=spec.shortest_path_m,
                       distance_to_success_m=spec.shortest_path_m)


LOST_SERVICE = frozenset({ErrorCode.TIMEOUT, ErrorCode.TRANSPORT, ErrorCode.NO_EPISODE})
"""Errors that say a service went away mid-episode (nobody answered, or a restarted simulator no
longer knows the episode) rather than that the episode itself went wrong."""


async def run_task(backend: Backend, task: EpisodeTask) -> EpisodeRecord:
    return (await _run_once(backend, task))[0]


async def run_task_retrying(backend: Backend, task: EpisodeTask, attempts: int = 3, wait_s: float = 300.0,
                            pause_s: float = 2.0) -> EpisodeRecord:
    """`--mode services`: an episode that lost a service (`LOST_SERVICE`: the simulator died and
    `lgr up` restarts it, say) is run again from its reset. A reset that finds nobody waits for
    the service to come back (up to `wait_s`); an episode that started and then lost a service
    is run at most `attempts` times in all. The last try's record is returned either way."""
    deadline = time.monotonic() + wait_s
    started = 0
    while True:
        record, lost, reset_ok = await _run_once(backend, task)
        started += reset_ok
        if lost is None or started >= attempts or time.monotonic() > deadline:
            return record
        log.warning("episode %s lost a service (%s); running it again from its reset (%d of %d started)",
                    task.episode_id, lost, started, attempts)
        # Same id, fresh state: the retry's reset reloads the simulator's episode, and its target
        # feedback starts a new map in the mapper and in the navigator's feed.
        await asyncio.sleep(pause_s)


async def _run_once(backend: Backend, task: EpisodeTask) -> tuple[EpisodeRecord, str | None, bool]:
    """The record, what service was lost (a `LOST_SERVICE` error, or None) and whether the reset
    succeeded."""
    spec, episode_id = task.spec, task.episode_id
    variant = parse_variant(task.policy)  # POLICY[@RANKER][+NOISE]: the navigator sees POLICY
    select = getattr(backend, "select", None)
    if select is not None:
        select(task)
    elif variant.in_process_only:
        raise ValueError(f"{task.policy}: rankers and noise presets per policy run in process only")
    started = time.perf_counter()
    reset = await backend.reset(ResetCommand(episode_id=episode_id, house=task.house, start=spec.start,
                                             target=spec.target_type))
    if reset.error is not None:
        navigate = NavigateResult(episode_id=episode_id, policy=task.policy, error=reset.error)
    else:
        navigate = await backend.navigate(NavigateCommand(
            episode_id=episode_id, target=spec.target, policy=variant.policy, seed=task.seed,
            max_viewpoints=task.max_viewpoints, max_distance_m=task.max_distance_m, site=task.site))
    judge = await backend.judge(JudgeQuery(episode_id=episode_id))
    wall_s = time.perf_counter() - started
    lost = next((f"{e.code.value}: {e.message}" for e in (navigate.error, judge.error)
                 if e is not None and e.code in LOST_SERVICE), None)
    if judge.error is not None:  # never judged: counts as a failure on l*
        judge = _unjudged(task)
    notes = getattr(backend, "episode_notes", None)  # what a backend observed beyond the results (ground truth)
    values = measure_episode(EpisodeOutcome(navigate, judge, wall_s, notes() if callable(notes) else {}))
    if navigate.error is not None:
        log.warning("episode %s: %s", episode_id, navigate.error.message)
    if task.picture is not None and lost is None:
        await _picture(backend, task, navigate, bool(values["success"]))
    return EpisodeRecord(house=spec.house_id, episode=spec.episode_id, policy=task.policy, target=spec.target,
                         **values), lost, reset.error is None


async def _picture(backend: Backend, task: EpisodeTask, navigate: NavigateResult, success: bool) -> None:
    """Draw the final map; a picture that cannot be drawn is logged, never fatal to the run."""
    from lgr_cli.evaluation.pictures import draw_episode

    final = await backend.final_map(task.episode_id)
    if final is None or final.grid_info.rows == 0 or final.grid_info.cols == 0:
        log.warning("no map to draw for %s", task.episode_id)
        return
    try:
        viewpoints = getattr(backend, "viewpoint_positions", None)  # where a backend knows them
        draw_episode(Path(task.picture), final, navigate, task, success, viewpoints)
    except (OSError, ValueError) as exc:
        log.warning("could not draw %s: %s", task.picture, exc)
