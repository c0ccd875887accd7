"""One evaluation episode, whatever runs it: reset the simulator, let the navigator drive, judge
with the simulator's ground truth, measure.

A `Backend` is what differs between `--mode inprocess` (the five cores in this process) and
`--mode services` (the running services over Zenoh): four calls for one robot id.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

from lgr_common.errors import ErrorCode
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
from lgr_navigator.metrics import EpisodeOutcome, measure

from lgr_cli.evaluation.variants import parse_variant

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

    @property
    def episode_id(self) -> str:
        # One id per (episode, policy): a new id is what starts a new map in the mapper.
        return f"{self.spec.episode_id}-{self.policy}"


@dataclass(frozen=True)
class EpisodeRecord:
    """One line of results.json (DESIGN §7, plus the other measures and why it stopped)."""

    house: str
    episode: str
    policy: str
    target: str
    success: bool
    spl: float
    path_length_m: float
    shortest_path_m: float
    viewpoints: int
    ranker_calls: int
    wall_s: float
    soft_spl: float
    distance_to_success_m: float
    stop_reason: str
    target_seen: bool
    bumps: int
    error: str | None = None
    found_by: str | None = None
    """`memory` or `lgr`: which search found the target (None when the robot did not stop at it)."""
    # Set by `--sequence` runs (sequences.py); None otherwise.
    query_index: int | None = None
    """1-based position of the query in its sequence."""
    sequence: int | None = None
    memory: bool | None = None
    robot: str | None = None
    moved: int | None = None
    """Objects moved since the previous query of the sequence."""
    # Stood within success distance of the target and drove on (near_target.py); in-process
    # only (ground truth), None in services mode.
    near_viewpoint: int | None = None
    near_cause: str | None = None
    near_sight: str | None = None
    left_near: bool | None = None
    driven_after_near_m: float | None = None

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def failed(cls, task: EpisodeTask, error: str) -> EpisodeRecord:
        """An episode that could not be run at all (a crashed worker, a bug): a failure on l*."""
        spec = task.spec
        return cls(house=spec.house_id, episode=spec.episode_id, policy=task.policy, target=spec.target,
                   success=False, spl=0.0, path_length_m=0.0, shortest_path_m=spec.shortest_path_m, viewpoints=0,
                   ranker_calls=0, wall_s=0.0, soft_spl=0.0, distance_to_success_m=spec.shortest_path_m,
                   stop_reason="error", target_seen=False, bumps=0, error=error)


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
        await asyncio.sleep(pause_s)
        if reset_ok:
            # The mapper keeps the map of an episode id it knows (a new id starts a new map): a reset
            # under another id, whose pose it sees first, makes the retry start from an empty map.
            await backend.reset(ResetCommand(episode_id=f"{task.episode_id}~lost{started}", house=task.house,
                                             start=task.spec.start, target=task.spec.target_type))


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
        judge = JudgeResult(episode_id=episode_id, shortest_path_m=spec.shortest_path_m,
                            distance_to_success_m=spec.shortest_path_m)
    values = measure(EpisodeOutcome(navigate, judge, wall_s))
    error = navigate.error.message if navigate.error is not None else None
    if error:
        log.warning("episode %s: %s", episode_id, error)
    if task.picture is not None and lost is None:
        await _picture(backend, task, navigate, bool(values["success"]))
    near = getattr(backend, "near_measures", None)  # in-process robots measure it (ground truth)
    near_fields = (near() if callable(near) else None) or {}
    return EpisodeRecord(
        house=spec.house_id, episode=spec.episode_id, policy=task.policy, target=spec.target,
        success=bool(values["success"]), spl=values["spl"], path_length_m=values["path_length_m"],
        shortest_path_m=values["shortest_path_m"], viewpoints=int(values["viewpoints"]),
        ranker_calls=int(values["ranker_calls"]), wall_s=round(values["wall_s"], 3), soft_spl=values["soft_spl"],
        distance_to_success_m=values["distance_to_success_m"], stop_reason=navigate.stop_reason,
        target_seen=navigate.target_seen, bumps=navigate.bumps, error=error, found_by=navigate.found_by,
        **near_fields,
    ), lost, reset.error is None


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
