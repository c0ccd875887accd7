"""The bridge service: LGR's bus on one side, the robot's Zenoh on the other.

On LGR's bus it answers the simulator's robot commands for its robot id, `lgr/{r}/sim/capture`
(turn, take the views, publish them on `lgr/{r}/views`) and `lgr/{r}/sim/move` (drive through
Nav2, publish the pose on `lgr/{r}/pose`), both published before the answer as the simulator
does; and it forwards `lgr/{r}/map` to the robot as `nav_msgs/OccupancyGrid`. There is no
`reset`, `episodes` or `judge`: a real robot starts where it stands and has no ground truth.
"""

from __future__ import annotations

import logging

from lgr_common import keys
from lgr_common.bus import Received
from lgr_common.logs import log_context
from lgr_common.messages import CaptureCommand, MapState, Message, MoveCommand
from lgr_common.service import ServiceContext

from lgr_ros2_bridge.bridge import Bridge
from lgr_ros2_bridge.robot import RobotLink
from lgr_ros2_bridge.settings import Ros2BridgeSettings

log = logging.getLogger(__name__)
COUNTERS = {
    "ros2_received": "samples taken from the robot, by topic",
    "ros2_dropped": "samples dropped, by topic and reason (no_attachment, bad_attachment, type_mismatch, bad_cdr, "
                    "unknown_encoding, stale_pose, size_mismatch, ...)",
    "ros2_published": "samples published to the robot, by topic",
    "ros2_captures": "viewpoints captured", "ros2_goals": "goals sent to Nav2",
    "ros2_goal_outcomes": "Nav2 goal outcomes (succeeded, aborted, canceled)",
}


async def main(ctx: ServiceContext[Ros2BridgeSettings]) -> None:
    settings = ctx.settings if isinstance(ctx.settings, Ros2BridgeSettings) else Ros2BridgeSettings.load()
    start(ctx, settings)


def start(ctx: ServiceContext, settings: Ros2BridgeSettings, link: RobotLink | None = None) -> Bridge:
    """Open the robot's session (unless given one) and declare the bridge on `ctx.bus`."""
    for name, text in COUNTERS.items():
        ctx.counters.describe(name, text)
    link = link if link is not None else RobotLink(settings, ctx.counters)
    robot = settings.robot_id
    bridge = Bridge(robot, link, settings, ctx.counters)

    async def capture(command: CaptureCommand, key: str) -> Message:
        with log_context(robot=robot, episode=command.episode_id, viewpoint=command.viewpoint):
            result, views = await bridge.capture(command)
        if views is not None:
            ctx.bus.publish(keys.views(robot), views)
        return result

    async def move(command: MoveCommand, key: str) -> Message:
        with log_context(robot=robot, episode=command.episode_id):
            result, pose = await bridge.move(command)
        if pose is not None:
            ctx.bus.publish(keys.pose(robot), pose)
        return result

    def on_map(received: Received[MapState]) -> None:
        bridge.publish_map(received.message)

    ctx.bus.queryable(keys.sim("capture", robot), CaptureCommand, capture)
    ctx.bus.queryable(keys.sim("move", robot), MoveCommand, move)
    ctx.bus.watch(keys.map_state(robot), MapState, on_map)

    async def close() -> None:
        link.close()

    ctx.on_stop(close)
    ctx.status = "ok"
    log.info("ros2-bridge ready: robot %s answers %s and %s; map to %s", robot, keys.sim("capture", robot),
             keys.sim("move", robot), settings.ros2_map_topic)
    return bridge
