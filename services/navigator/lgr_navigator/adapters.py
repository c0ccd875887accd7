"""Bus adapters of the episode loop's ports (on Zenoh, or on the in-process LoopbackBus of `lgr
eval --mode inprocess`): the simulator's queryables and the mapper's map publications and
queryables, for one robot id.

`MapFeed` holds one wildcard subscription to `lgr/*/map` for the whole process and keeps the
newest map per robot; `map_after` waits on it for the viewpoint it needs, and asks the mapper
for a snapshot now and then in case a publication was lost.
"""

from __future__ import annotations

import asyncio
import contextlib
import time

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import LgrError, QueryTimeout
from lgr_common.messages import (
    AbsenceReport,
    CaptureCommand,
    CaptureResult,
    FrontierFeedback,
    MapState,
    MoveCommand,
    MoveResult,
    RecallQuery,
    RecallResult,
    SnapshotQuery,
)


class BusSimulator:
    """SimulatorPort over the simulator's queryables `lgr/{r}/sim/{capture,move}`."""

    def __init__(self, bus: Bus, robot: str, timeout_s: float = 60.0) -> None:
        self.bus, self.robot, self.timeout_s = bus, robot, timeout_s

    async def capture(self, command: CaptureCommand) -> CaptureResult:
        return await self.bus.query(keys.sim("capture", self.robot), command, CaptureResult, self.timeout_s)

    async def move(self, command: MoveCommand) -> MoveResult:
        return await self.bus.query(keys.sim("move", self.robot), command, MoveResult, self.timeout_s)


def _covers(state: MapState | None, episode_id: str, viewpoint: int) -> bool:
    """Whether `state` has integrated `viewpoint` of `episode_id`. `MapState.viewpoint` is the
    last integrated index, and 0 also before any: the map of a run that has integrated none (the
    answer to its target feedback, which may hold a site map's grid) has `viewpoints == 0`."""
    return (state is not None and state.episode_id == episode_id and state.viewpoints > 0
            and state.viewpoint >= viewpoint)


class MapFeed:
    """The newest MapState of every robot, from one subscription to `lgr/*/map`."""

    def __init__(self, bus: Bus) -> None:
        self._subscription = bus.subscribe(keys.map_state(), MapState)
        self._latest: dict[str, MapState] = {}
        self._changed = asyncio.Condition()

    async def run(self) -> None:
        async for received in self._subscription:
            async with self._changed:
                self._latest[keys.robot_of(received.key)] = received.message
                self._changed.notify_all()

    def offer(self, robot: str, state: MapState, run_starts: bool = False) -> None:
        """A map state obtained another way (snapshot, feedback answer); kept if newer, or always
        when `run_starts` (the answer to a run's target feedback: the run's own map, which
        replaces the map of an earlier run of the same episode id, a retry's lost attempt)."""
        current = self._latest.get(robot)
        if (run_starts or current is None or current.episode_id != state.episode_id
                or state.viewpoint >= current.viewpoint):
            self._latest[robot] = state

    async def wait(self, robot: str, episode_id: str, viewpoint: int, timeout_s: float) -> MapState | None:
        """The robot's map once it covers `viewpoint` of `episode_id`, or None after `timeout_s`."""
        async with self._changed:
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(
                    self._changed.wait_for(lambda: _covers(self._latest.get(robot), episode_id, viewpoint)),
                    timeout_s)
            state = self._latest.get(robot)
            return state if _covers(state, episode_id, viewpoint) else None


class BusMapper:
    """MapperPort over `lgr/{r}/map` and the mapper's queryables `lgr/{r}/mapper/{snapshot,feedback}`."""

    def __init__(self, bus: Bus, feed: MapFeed, robot: str, timeout_s: float = 120.0,
                 poll_s: float = 5.0, query_timeout_s: float = 10.0) -> None:
        self.bus, self.feed, self.robot = bus, feed, robot
        self.timeout_s, self.poll_s, self.query_timeout_s = timeout_s, poll_s, query_timeout_s

    async def map_after(self, episode_id: str, viewpoint: int) -> MapState:
        deadline = time.monotonic() + self.timeout_s
        while (left := deadline - time.monotonic()) > 0:
            state = await self.feed.wait(self.robot, episode_id, viewpoint, min(self.poll_s, left))
            if state is not None:
                return state
            with contextlib.suppress(LgrError):  # the mapper may be busy; keep waiting
                snapshot = await self.bus.query(keys.mapper("snapshot", self.robot),
                                                SnapshotQuery(episode_id=episode_id), MapState, self.query_timeout_s)
                if _covers(snapshot, episode_id, viewpoint):
                    self.feed.offer(self.robot, snapshot)
                    return snapshot
        raise QueryTimeout(f"no map of viewpoint {viewpoint} of {episode_id} for {self.robot} "
                           f"within {self.timeout_s:g} s",
                           robot=self.robot, episode=episode_id, viewpoint=viewpoint)

    async def feedback(self, feedback: FrontierFeedback) -> MapState:
        state = await self.bus.query(keys.mapper("feedback", self.robot), feedback, MapState, self.query_timeout_s)
        self.feed.offer(self.robot, state, run_starts=feedback.target is not None)
        return state


class BusMemory:
    """MemoryPort over the mapper's MRID queryables `lgr/{r}/mapper/{recall,absent}`."""

    def __init__(self, bus: Bus, robot: str, timeout_s: float = 10.0) -> None:
        self.bus, self.robot, self.timeout_s = bus, robot, timeout_s

    async def recall(self, query: RecallQuery) -> RecallResult:
        return await self.bus.query(keys.mapper("recall", self.robot), query, RecallResult, self.timeout_s)

    async def absent(self, report: AbsenceReport) -> RecallResult:
        return await self.bus.query(keys.mapper("absent", self.robot), report, RecallResult, self.timeout_s)
