"""The navigator service: answers `lgr/{r}/navigator/run` (NavigateCommand -> NavigateResult)
for every robot id, driving the episode loop through the bus adapters of its ports.

One episode at a time per robot: a second `run` for a robot that is driving is refused with an
error (a queued run would drive a robot whose simulator another episode has just reset).
"""

from __future__ import annotations

import logging

from lgr_common import keys
from lgr_common.errors import ContractError
from lgr_common.logs import log_context
from lgr_common.messages import NavigateCommand, NavigateResult
from lgr_common.service import ServiceContext

from lgr_navigator.adapters import BusMapper, BusMemory, BusSimulator, MapFeed
from lgr_navigator.episode import run_episode
from lgr_navigator.settings import NavigatorSettings

log = logging.getLogger(__name__)


async def main(ctx: ServiceContext[NavigatorSettings]) -> None:
    settings = ctx.settings
    config = settings.config()
    feed = MapFeed(ctx.bus)
    ctx.spawn(feed.run(), name="map-feed")
    driving: dict[str, str] = {}
    for name, text in (("episodes", "episodes run, by policy and stop reason"),
                       ("episode_errors", "episodes ended by an error, by error code"),
                       ("bumps", "bumper stops"), ("viewpoints", "viewpoints captured")):
        ctx.counters.describe(name, text)

    async def run(command: NavigateCommand, key: str) -> NavigateResult:
        robot = keys.robot_of(key)
        if robot in driving:
            raise ContractError(f"robot {robot} is already driving episode {driving[robot]}", robot=robot)
        driving[robot] = command.episode_id
        try:
            with log_context(robot=robot):
                sim = BusSimulator(ctx.bus, robot, settings.navigator_command_timeout_s)
                mapper = BusMapper(ctx.bus, feed, robot, settings.navigator_map_timeout_s,
                                   settings.navigator_snapshot_poll_s, settings.navigator_command_timeout_s)
                memory = BusMemory(ctx.bus, robot, settings.navigator_command_timeout_s)
                result = await run_episode(command, sim, mapper, config, memory=memory)
        finally:
            del driving[robot]
        ctx.counters.inc("episodes", policy=command.policy, stop=result.stop_reason)
        ctx.counters.inc("bumps", result.bumps)
        ctx.counters.inc("viewpoints", result.viewpoints)
        if result.error is not None:
            ctx.counters.inc("episode_errors", code=result.error.code)
        return result

    ctx.bus.queryable(keys.navigator("run"), NavigateCommand, run)
    ctx.status = "ok"
