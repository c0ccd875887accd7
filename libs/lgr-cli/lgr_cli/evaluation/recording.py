"""`lgr eval --rerun SINK`: every episode of the evaluation into Rerun (see `lgr_cli.rerun_view`).

The evaluator tells the view what it asks and what it is answered (reset, navigate, judge) and
the ground-truth footprints of the target, which only it knows; the rest comes from where the
services would publish it: the in-process robot's tap (`--mode inprocess`) or a bus tap on the
evaluator's own session (`--mode services`).
"""

from __future__ import annotations

import logging

from lgr_common import keys
from lgr_common.messages import (
    JudgeQuery,
    JudgeResult,
    MapState,
    NavigateCommand,
    NavigateResult,
    ResetCommand,
    ResetResult,
)
from lgr_common.messages.base import Message

from lgr_cli.rerun_view import RerunView, parse_sink

log = logging.getLogger(__name__)


class EvalRecording:
    def __init__(self, sink: str) -> None:
        self.view = RerunView(parse_sink(sink))
        self._taps: list = []

    def tap(self, key: str, message: Message) -> None:
        """What a robot publishes (the in-process robot calls this where a service would publish)."""
        try:
            self.view.observe(key, message)
        except Exception:  # a picture is never worth an episode
            log.exception("rerun: could not log %s", type(message).__name__)

    def watch(self, bus) -> None:
        """Everything on the evaluator's bus (services mode)."""
        from lgr_cli.tap import BusTap

        self._taps.append(BusTap(bus.session, f"{keys.ROOT}/**", lambda t: self.tap(t.key, t.message)))

    def backend(self, backend) -> Recorded:
        return Recorded(backend, self)

    def close(self):
        for tap in self._taps:
            tap.close()
        return self.view.close()


class Recorded:
    """A Backend that tells the recording what the evaluator asks and is answered."""

    def __init__(self, backend, recording: EvalRecording) -> None:
        self.inner, self.recording = backend, recording

    @property
    def robot_id(self) -> str:
        return self.inner.robot_id

    @property
    def viewpoint_positions(self):
        return getattr(self.inner, "viewpoint_positions", None)

    async def reset(self, command: ResetCommand) -> ResetResult:
        self.recording.tap(keys.sim("reset", self.robot_id), command)
        try:
            from lgr_cli.evaluation.pictures import target_footprints

            footprints = target_footprints(command.house, command.target)
            self.recording.view.ground_truth(self.robot_id, command.episode_id, footprints)
        except Exception as exc:  # no ground truth to draw: the recording goes on without it
            log.warning("rerun: no ground-truth footprints for %s: %s", command.episode_id, exc)
        return await self.inner.reset(command)

    async def navigate(self, command: NavigateCommand) -> NavigateResult:
        self.recording.tap(keys.navigator("run", self.robot_id), command)
        result = await self.inner.navigate(command)
        self.recording.tap(keys.navigator("run", self.robot_id), result)
        return result

    async def judge(self, query: JudgeQuery) -> JudgeResult:
        result = await self.inner.judge(query)
        self.recording.tap(keys.sim("judge", self.robot_id), result)
        return result

    async def final_map(self, episode_id: str) -> MapState | None:
        return await self.inner.final_map(episode_id)
