"""`lgr ros2-bridge`: run the bridge (configured by LGR_* and LGR_ROS2_* variables);
`lgr ros2-bridge find TARGET`: ask the navigator to find a target with the robot, print the result."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import time

from lgr_common.service import serve

from lgr_ros2_bridge import __version__

NAME = "ros2-bridge"
log = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> int | None:
    """`lgr ros2-bridge`: join a ROS 2 robot (rmw_zenoh, or zenoh-bridge-ros2dds) to LGR."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["find"]:
        return find_main(argv[1:])
    parser = argparse.ArgumentParser(prog="lgr ros2-bridge", description=main.__doc__,
                                     epilog="`lgr ros2-bridge find TARGET` starts a search (see --help there)")
    parser.parse_args(argv)
    from lgr_ros2_bridge.service import main as service_main
    from lgr_ros2_bridge.settings import Ros2BridgeSettings

    serve(NAME, Ros2BridgeSettings.load(), service_main, __version__)
    return None


def find_main(argv: list[str]) -> int:
    """`lgr ros2-bridge find TARGET`: the navigator drives the robot until it finds TARGET (or gives up)."""
    parser = argparse.ArgumentParser(prog="lgr ros2-bridge find", description=find_main.__doc__)
    parser.add_argument("target", help='what to find, in plain words ("toilet")')
    parser.add_argument("--policy", default="lgr-fused")
    parser.add_argument("--max-viewpoints", type=int, default=40)
    parser.add_argument("--max-distance-m", type=float, default=200.0)
    parser.add_argument("--timeout-s", type=float, default=3600.0, help="how long the search may take")
    parser.add_argument("--connect-timeout-s", type=float, default=30.0, help="how long to look for the navigator")
    args = parser.parse_args(argv)
    from lgr_common import keys
    from lgr_common.bus import Bus
    from lgr_common.errors import LgrError, QueryTimeout
    from lgr_common.logs import setup_logging
    from lgr_common.messages import NavigateCommand, NavigateResult
    from lgr_common.settings import LgrSettings

    settings = LgrSettings.load()
    setup_logging("ros2-bridge-find", "WARNING")
    command = NavigateCommand(episode_id=f"ros2-{time.strftime('%Y%m%d-%H%M%S')}", target=args.target,
                              policy=args.policy, max_viewpoints=args.max_viewpoints,
                              max_distance_m=args.max_distance_m)

    async def run() -> NavigateResult:
        bus = Bus.open(settings)
        deadline = time.monotonic() + args.connect_timeout_s
        try:
            while True:
                asked = time.monotonic()
                try:
                    return await bus.query(keys.navigator("run", settings.robot_id), command, NavigateResult,
                                           args.timeout_s)
                except QueryTimeout:
                    # At once: no navigator reached yet (the peers are still connecting); later: a real timeout.
                    if time.monotonic() - asked > 5.0 or time.monotonic() > deadline:
                        raise
                    await asyncio.sleep(0.5)
        finally:
            bus.close()

    try:
        result = asyncio.run(run())
    except LgrError as exc:
        log.error("lgr ros2-bridge find: %s", exc.message)
        return 2
    # The command's output, for a pipe (`| jq`): the search's result as JSON on stdout.
    sys.stdout.write(result.model_dump_json(indent=2) + "\n")
    return 0 if result.stop_reason == "target_reached" else 1
