"""The episode loop: capture -> map -> subgoal -> plan -> drive, until the target is reached,
the budget is spent, no frontier is left, or the robot is stuck.

`run_episode` talks to the world only through two small ports, so the same loop drives the
simulator and mapper through the navigator service's bus adapters (over Zenoh, or the LoopbackBus
of `lgr eval --mode inprocess`), or fakes in tests:

    SimulatorPort.capture(CaptureCommand) -> CaptureResult     (8 views published/handed on)
    SimulatorPort.move(MoveCommand) -> MoveResult              (stops on a bumper contact)
    MapperPort.map_after(episode_id, viewpoint) -> MapState    (once that viewpoint is integrated)
    MapperPort.feedback(FrontierFeedback) -> MapState          (the target, once at the start; then
                                                               frontiers the navigator cannot reach)
    MemoryPort.recall(RecallQuery) -> RecallResult             (MRID: where the target was seen at the site)
    MemoryPort.absent(AbsenceReport) -> RecallResult           (a remembered place found empty)

With a `site` in the command and a memory port, MRID is asked once before the first capture; a
confident answer starts the map-based search (`map_search.py`), anything else (no answer, an
error: the memory failing) leaves the episode to LGR alone, as without a site.
"""

from __future__ import annotations

import logging
import math
from enum import Enum
from typing import Protocol

from lgr_common.errors import ContractError, LgrError, QueryTimeout
from lgr_common.logs import log_context
from lgr_common.messages import (
    AbsenceReport,
    CaptureCommand,
    CaptureResult,
    FrontierFeedback,
    MapState,
    MoveCommand,
    MoveResult,
    NavigateCommand,
    NavigateResult,
    RecallQuery,
    RecallResult,
    RobotPose,
)
from lgr_common.messages.navigation import StopReason
from lgr_common.robot import bumper_contact

from lgr_navigator.config import NavigatorConfig
from lgr_navigator.navigator import Navigator, truncate
from lgr_navigator.policies import make_policy
from lgr_navigator.vocabulary import Subgoal

log = logging.getLogger(__name__)


class SimulatorPort(Protocol):
    async def capture(self, command: CaptureCommand) -> CaptureResult: ...
    async def move(self, command: MoveCommand) -> MoveResult: ...


class MapperPort(Protocol):
    async def map_after(self, episode_id: str, viewpoint: int) -> MapState: ...
    async def feedback(self, feedback: FrontierFeedback) -> MapState: ...


class MemoryPort(Protocol):
    async def recall(self, query: RecallQuery) -> RecallResult: ...
    async def absent(self, report: AbsenceReport) -> RecallResult: ...


class Arrival(Enum):
    """How a drive towards a subgoal ended."""

    TARGET = "target"
    """At the target's goal: the episode succeeds."""
    SUBGOAL = "subgoal"
    """At another subgoal (a frontier, a lookout, ...)."""
    SHORT = "short"
    """Not there: cut short by the segment limit or the budget, or the subgoal was given up."""


class _Episode:
    """Book-keeping of one run: odometry, trajectory, counters."""

    def __init__(self, command: NavigateCommand) -> None:
        self.command = command
        self.path_length_m = 0.0
        self.viewpoints = 0
        self.bumps = 0
        self.ranker_calls = 0
        self.pose: RobotPose | None = None
        self.trajectory: list[tuple[float, float]] = []

    def at(self, pose: RobotPose) -> None:
        self.pose = pose
        self.trajectory.append((pose.x, pose.z))

    def budget_left_m(self) -> float:
        return self.command.max_distance_m - self.path_length_m

    def result(self, stop: StopReason, navigator: Navigator | None, error: LgrError | None = None) -> NavigateResult:
        search = navigator.map_search if navigator is not None else None
        return NavigateResult(
            found_by=navigator.found_by if navigator is not None and stop == "target_reached" else None,
            memory_tries=search.tries if search is not None else 0,
            memory_absent=len(search.absent) if search is not None else 0,
            episode_id=self.command.episode_id, policy=self.command.policy, stop_reason=stop,
            target_seen=navigator.target_seen if navigator is not None else False, viewpoints=self.viewpoints, path_length_m=self.path_length_m,
            ranker_calls=self.ranker_calls, bumps=self.bumps, final_pose=self.pose, trajectory=self.trajectory,
            error=error.info() if error is not None else None,
        )


async def run_episode(command: NavigateCommand, sim: SimulatorPort, mapper: MapperPort,
                      config: NavigatorConfig, memory: MemoryPort | None = None) -> NavigateResult:
    """Drive one episode from the robot's current pose. Never raises for what the world does:
    a failed command ends the episode with `stop_reason="error"` and the error in the result."""
    episode = _Episode(command)
    try:
        policy = make_policy(command.policy, config)
    except ValueError as exc:
        return episode.result("error", None, ContractError(str(exc), policy=command.policy))
    navigator = Navigator(config, policy, command.target, command.episode_id, command.seed)
    with log_context(episode=command.episode_id):
        try:
            stop = await _loop(episode, navigator, sim, mapper, config, memory)
        except LgrError as exc:
            log.warning("episode ended by an error: %s", exc.message)
            return episode.result("error", navigator, exc)
    log.info("episode done: %s after %d viewpoints, %.1f m%s", stop, episode.viewpoints, episode.path_length_m,
             f", found by {navigator.found_by}" if stop == "target_reached" else "")
    return episode.result(stop, navigator)


async def _recall(command: NavigateCommand, memory: MemoryPort | None) -> RecallResult | None:
    """MRID's answer for the episode's target, or None (no site, no memory, or it failed)."""
    if command.site is None or memory is None:
        return None
    try:
        return await memory.recall(RecallQuery(site=command.site, type=command.target))
    except LgrError as exc:  # MRID failing is no reason to fail the search: LGR alone
        log.warning("MRID did not answer (%s); searching with LGR alone", exc.message)
        return None


async def _report_absent(memory: MemoryPort | None, command: NavigateCommand, absent: list[int], viewpoint: int,
                         robot_id: str) -> None:
    if memory is None or command.site is None:
        return
    for object_id in absent:
        try:
            await memory.absent(AbsenceReport(site=command.site, type=command.target, object_id=object_id,
                                              robot_id=robot_id, episode_id=command.episode_id, viewpoint=viewpoint))
        except LgrError as exc:
            log.warning("could not report remembered %s %d absent: %s", command.target, object_id, exc.message)


async def _loop(episode: _Episode, navigator: Navigator, sim: SimulatorPort, mapper: MapperPort,
                config: NavigatorConfig, memory: MemoryPort | None = None) -> StopReason:
    command = episode.command
    # The mapper learns the target (what it asks the ranker about) before the first viewpoint,
    # and the site whose memory this episode's views feed.
    await mapper.feedback(FrontierFeedback(episode_id=command.episode_id, target=command.target,
                                           site=command.site if memory is not None else None))
    recalled = await _recall(command, memory)
    still = 0
    for viewpoint in range(command.max_viewpoints):
        with log_context(viewpoint=viewpoint):
            captured = await sim.capture(CaptureCommand(episode_id=command.episode_id, viewpoint=viewpoint))
            captured.raise_for_error()
            if captured.pose is None:
                raise ContractError("capture result without a pose", viewpoint=viewpoint)
            if episode.pose is None:
                episode.at(captured.pose)
            episode.pose = captured.pose
            episode.viewpoints += 1
            state = await _map_of(command.episode_id, viewpoint, sim, mapper, config.map_retries)
            episode.ranker_calls = state.ranker_calls
            if viewpoint == 0 and recalled is not None and recalled.confident:
                navigator.remember(recalled.objects, (captured.pose.x, captured.pose.z))
            decision = navigator.decide(state, captured.pose)
            if decision.absent:
                await _report_absent(memory, command, decision.absent, viewpoint, state.robot_id)
            if decision.unreachable:
                await _report(mapper, command.episode_id, decision.unreachable, captured.pose)
            if decision.stop is not None:
                return decision.stop
            assert decision.subgoal is not None
            before = (captured.pose.x, captured.pose.z)
            arrival = await _drive(episode, navigator, state, decision.subgoal, sim, mapper, config)
            if arrival is Arrival.TARGET:
                return "target_reached"
            if episode.budget_left_m() <= 1e-6:
                return "budget_distance"
            assert episode.pose is not None
            still = still + 1 if math.dist(before, (episode.pose.x, episode.pose.z)) < config.stuck_distance_m else 0
            if still >= config.stuck_viewpoints:
                return "stuck"
    return "budget_viewpoints"


async def _map_of(episode_id: str, viewpoint: int, sim: SimulatorPort, mapper: MapperPort, retries: int) -> MapState:
    """The map once `viewpoint` is integrated. A map that never comes (the mapper restarted
    and lost the views in flight) is asked for again by capturing the same viewpoint again: the
    robot has not moved, and a mapper that did integrate it ignores the repeat."""
    attempt = 0
    while True:
        try:
            return await mapper.map_after(episode_id, viewpoint)
        except QueryTimeout:
            if attempt == retries:
                raise
            attempt += 1
            log.warning("no map of viewpoint %d yet; capturing it again (%d of %d)", viewpoint, attempt, retries)
            (await sim.capture(CaptureCommand(episode_id=episode_id, viewpoint=viewpoint))).raise_for_error()


async def _drive(episode: _Episode, navigator: Navigator, state: MapState, subgoal: Subgoal, sim: SimulatorPort,
                 mapper: MapperPort, config: NavigatorConfig) -> Arrival:
    """Drive towards `subgoal`, replanning on the viewpoint's map (`state`) after each bumper stop."""
    command = episode.command
    replans = 0
    while True:
        pose = episode.pose
        assert pose is not None
        limit = episode.budget_left_m()
        if config.max_segment_m is not None:
            limit = min(limit, config.max_segment_m)
        waypoints = truncate(subgoal.waypoints, (pose.x, pose.z), limit)
        if waypoints:
            moved = await sim.move(MoveCommand(episode_id=command.episode_id, waypoints=waypoints))
            moved.raise_for_error()
            if moved.pose is None:
                raise ContractError("move result without a pose")
            episode.path_length_m += moved.distance_m
            navigator.drove(moved.distance_m)
            episode.trajectory.extend(waypoints[: moved.waypoints_reached])
            episode.at(moved.pose)
        else:
            moved = None
        if navigator.reached(subgoal, episode.pose):
            navigator.arrived(subgoal)
            return Arrival.TARGET if subgoal.kind == "target" else Arrival.SUBGOAL
        if moved is None or not moved.bumped:
            return Arrival.SHORT  # cut short by the segment limit or the budget
        episode.bumps += 1
        contact = moved.contact_xz or bumper_contact(moved.pose, config.robot_radius_m)
        navigator.add_contact(contact)
        replans += 1
        log.info("bumper stop at (%.2f, %.2f); replan #%d", contact[0], contact[1], replans)
        if replans <= config.max_replans:
            decision = navigator.replan(state, subgoal, moved.pose)
        else:
            decision = navigator.give_up(subgoal)
        if decision.unreachable:
            await _report(mapper, command.episode_id, decision.unreachable, moved.pose)
        if decision.subgoal is None or episode.budget_left_m() <= 1e-6:
            return Arrival.SHORT
        subgoal = decision.subgoal


async def _report(mapper: MapperPort, episode_id: str, unreachable: list[int], pose: RobotPose) -> None:
    await mapper.feedback(FrontierFeedback(episode_id=episode_id, unreachable=sorted(set(unreachable)), pose=pose))

