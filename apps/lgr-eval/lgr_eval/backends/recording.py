"""`lgr eval --rerun SINK` and `--record FILE.mcap`: every episode of the evaluation into Rerun
(see `lgr_cli.observe.rerun_view`) and into an MCAP recording (see `lgr_cli.observe.bag`).

The evaluator tells them what it asks and what it is answered (reset, navigate, judge, on their
query keys: a bus recording never sees those) and Rerun the ground-truth footprints of the
target, which only it knows; the rest comes from where the services would publish it: the
in-process stack's watch of its loopback bus (`--mode inprocess`) or a bus tap on the
evaluator's own session (`--mode services`).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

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

from lgr_cli.observe.bag import BagWriter

log = logging.getLogger(__name__)


class EvalRecording:
    def __init__(self, rerun: str | None = None, mcap: Path | None = None) -> None:
        self.view = None
        if rerun is not None:  # imported here: rerun-sdk is an extra (lgr-cli[rerun])
            from lgr_cli.observe.rerun_view import RerunView, parse_sink

            self.view = RerunView(parse_sink(rerun))
        self.bag = BagWriter(mcap) if mcap is not None else None
        self._taps: list = []
        self.seconds = 0.0
        """Time spent recording, in the evaluation's own thread (what recording costs it)."""

    def tap(self, key: str, message: Message) -> None:
        """What a robot's services publish (the in-process stack calls this for what it watches)."""
        started = time.perf_counter()
        try:
            if self.view is not None:
                self.view.observe(key, message)
            if self.bag is not None:
                self.bag.write(key, message)
        except Exception:  # a recording is never worth an episode
            log.exception("could not record %s on %s", type(message).__name__, key)
        finally:
            self.seconds += time.perf_counter() - started

    def watch(self, bus) -> None:
        """Everything on the evaluator's bus (services mode)."""
        from lgr_cli.observe.tap import BusTap

        self._taps.append(BusTap(bus.session, f"{keys.ROOT}/**", lambda t: self.tap(t.key, t.message)))

    def backend(self, backend) -> Recorded:
        return Recorded(backend, self)

    def close(self) -> list[str]:
        """Finish the recordings; a line for the user about each."""
        for tap in self._taps:
            tap.close()
        started = time.perf_counter()
        lines = []
        if self.view is not None:
            recorded = self.view.close()
            if recorded is not None:
                lines.append(f"rerun: {recorded} ({self.view.recordings} episodes; open with `rerun {recorded}`)")
        if self.bag is not None:
            self.bag.close()
            lines.append(f"mcap: {self.bag.path} ({self.bag.counts.total()} messages on {len(self.bag.counts)} keys)")
        lines.append(f"recording cost {self.seconds:.2f} s while the episodes ran, {time.perf_counter() - started:.2f} s "
                     "to finish the files")
        return lines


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

    def episode_notes(self) -> dict:
        notes = getattr(self.inner, "episode_notes", None)
        return notes() if callable(notes) else {}

    async def reset(self, command: ResetCommand) -> ResetResult:
        self.recording.tap(keys.sim("reset", self.robot_id), command)
        if self.recording.view is not None:
            try:
                from lgr_eval.results.pictures import target_footprints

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
