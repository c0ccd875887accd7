"""One evaluation episode, whatever runs it: reset the simulator, let the navigator drive, judge
with the simulator's ground truth, measure.

A `Backend` is four calls for one robot id: `ServicesRobot` over the bus, which `--mode
services` drives over Zenoh and `--mode inprocess` over the LoopbackBus of the services it runs
in this process (`backends.inprocess.StackRobot`, which adds what only the evaluation knows).

The final map's picture is a hook the caller hands in (`draw`: `results.pictures.draw_episode`
for the executors), so the runner knows nothing of how results are drawn.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from lgr_common.errors import ErrorCode
from lgr_common.messages import (
    JudgeQuery,
    JudgeResult,
    MapState,
    NavigateCommand,
    NavigateResult,
    ResetCommand,
    ResetResult,
)
from lgr_navigator.measures import EpisodeOutcome, measure_episode

from lgr_eval.bounds.variants import parse_variant
from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask, episode_fields, unjudged

log = logging.getLogger(__name__)


class Backend(Protocol):
    robot_id: str

    async def reset(self, command: ResetCommand) -> ResetResult: ...
    async def navigate(self, command: NavigateCommand) -> NavigateResult: ...
    async def judge(self, query: JudgeQuery) -> JudgeResult: ...
    async def final_map(self, episode_id: str) -> MapState | None: ...


DrawEpisode = Callable[[Path, MapState, NavigateResult, EpisodeTask, bool, list[tuple[float, float]] | None], None]
"""Draws an episode's final map into a PNG file: `(path, final map, navigate result, task,
success, viewpoint positions)` (`results.pictures.draw_episode`); raises OSError or ValueError
when it cannot."""


LOST_SERVICE = frozenset({ErrorCode.TIMEOUT, ErrorCode.TRANSPORT, ErrorCode.NO_EPISODE})
"""Errors that say a service went away mid-episode (nobody answered, or a restarted simulator no
longer knows the episode) rather than that the episode itself went wrong."""


async def run_task(backend: Backend, task: EpisodeTask, draw: DrawEpisode | None = None) -> EpisodeRecord:
    """One episode; `draw` draws its final map where the task asks for a picture."""
    return (await _run_once(backend, task, draw))[0]


async def run_task_retrying(backend: Backend, task: EpisodeTask, attempts: int = 3, wait_s: float = 300.0,
                            pause_s: float = 2.0, draw: DrawEpisode | None = None) -> EpisodeRecord:
    """`--mode services`: an episode that lost a service (`LOST_SERVICE`: the simulator died and
    `lgr up` restarts it, say) is run again from its reset. A reset that finds nobody waits for
    the service to come back (up to `wait_s`); an episode that started and then lost a service
    is run at most `attempts` times in all. The last try's record is returned either way."""
    deadline = time.monotonic() + wait_s
    started = 0
    while True:
        record, lost, reset_ok = await _run_once(backend, task, draw)
        started += reset_ok
        if lost is None or started >= attempts or time.monotonic() > deadline:
            return record
        log.warning("episode %s lost a service (%s); running it again from its reset (%d of %d started)",
                    task.episode_id, lost, started, attempts)
        # Same id, fresh state: the retry's reset reloads the simulator's episode, and its target
        # feedback starts a new map in the mapper and in the navigator's feed.
        await asyncio.sleep(pause_s)


async def _run_once(backend: Backend, task: EpisodeTask,
                    draw: DrawEpisode | None) -> tuple[EpisodeRecord, str | None, bool]:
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
        judge = unjudged(task)
    notes = getattr(backend, "episode_notes", None)  # what a backend observed beyond the results (ground truth)
    values = measure_episode(EpisodeOutcome(navigate, judge, wall_s, notes() if callable(notes) else {}))
    if navigate.error is not None:
        log.warning("episode %s: %s", episode_id, navigate.error.message)
    if task.picture is not None and lost is None:
        if draw is None:
            log.warning("no picture drawer for %s: its picture is not drawn", episode_id)
        else:
            await _picture(backend, task, navigate, bool(values["success"]), draw)
    return EpisodeRecord(house=spec.house_id, episode=spec.episode_id, policy=task.policy, target=spec.target,
                         **values, **episode_fields(spec)), lost, reset.error is None


async def _picture(backend: Backend, task: EpisodeTask, navigate: NavigateResult, success: bool,
                   draw: DrawEpisode) -> None:
    """Draw the final map; a picture that cannot be drawn is logged, never fatal to the run."""
    final = await backend.final_map(task.episode_id)
    if final is None or final.grid_info.rows == 0 or final.grid_info.cols == 0:
        log.warning("no map to draw for %s", task.episode_id)
        return
    try:
        viewpoints = getattr(backend, "viewpoint_positions", None)  # where a backend knows them
        draw(Path(task.picture), final, navigate, task, success, viewpoints)
    except (OSError, ValueError) as exc:
        log.warning("could not draw %s: %s", task.picture, exc)


async def run_guarded(backend: Backend, task: EpisodeTask, retry: bool = False,
                      draw: DrawEpisode | None = None) -> EpisodeRecord:
    """One episode; a bug that escapes it is recorded as that episode's error, and the run goes on.
    `retry`: an episode that lost a service is run again (`run_task_retrying`)."""
    try:
        return await (run_task_retrying(backend, task, draw=draw) if retry else run_task(backend, task, draw))
    except Exception as exc:
        log.exception("episode %s failed", task.episode_id)
        return EpisodeRecord.failed(task, f"{type(exc).__name__}: {exc}")
