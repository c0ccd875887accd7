"""`lgr ros2-bridge`: run the bridge (configured by LGR_* and LGR_ROS2_* variables)."""

from __future__ import annotations

import argparse

from lgr_common.service import serve

from lgr_ros2_bridge import __version__

NAME = "ros2-bridge"


def main(argv: list[str] | None = None) -> None:
    """`lgr ros2-bridge`: join a ROS 2 robot (rmw_zenoh, or zenoh-bridge-ros2dds) to LGR."""
    parser = argparse.ArgumentParser(prog="lgr ros2-bridge", description=main.__doc__)
    parser.parse_args(argv)
    from lgr_ros2_bridge.service import main as service_main
    from lgr_ros2_bridge.settings import Ros2BridgeSettings

    serve(NAME, Ros2BridgeSettings.load(), service_main, __version__)
