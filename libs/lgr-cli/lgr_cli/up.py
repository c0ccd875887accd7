"""`lgr up`: start the five services locally (Zenoh peers on loopback, no Docker), supervised.

Ctrl-C or SIGTERM stops them all. With `LGR_REDIS_URL` set, ranker workers run beside the API
(`--ranker-workers`, default 1); without it the API ranks inline. The ranker API listens where
`LGR_RANKER_URL` points (default http://127.0.0.1:8751), so its clients find it; the Zenoh ports
start at `LGR_ZENOH_BASE_PORT` (default 7451).

This is the insecure loopback mode (no TLS, no authentication: one machine only), and it says so
on start; the secure mode for a network is docker-compose.yml's, set up by `lgr certs`.

`--rerun [SINK]` (or `LGR_RERUN=SINK`) also runs `lgr rerun`, a bus tap that streams every robot's
views, detections, maps and poses to Rerun (default `web`: the SDK's web viewer on
http://127.0.0.1:9090; `rerun+http://HOST:9876/proxy` for a viewer already running, `spawn` for
the native one, `FILE.rrd` to save). It is a sixth supervised process: the services do not know
it is there, and a viewer that is not running slows none of them.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
from urllib.parse import urlsplit

from lgr_common import security
from lgr_common.keys import SERVICES
from lgr_common.settings import DEFAULT_RANKER_URL, LgrSettings

from lgr_cli.configuration import load_service_settings, settings_class
from lgr_cli.supervisor import ProcessSpec, Supervisor


def commands(ranker_url: str) -> dict[str, list[str]]:
    url = urlsplit(ranker_url)
    return {
        "simulator": ["simulator"],
        "perception": ["perception"],
        "mapper": ["mapper"],
        "ranker": ["ranker", "api", "--host", url.hostname or "127.0.0.1", "--port", str(url.port or 80)],
        "navigator": ["navigator"],
    }


ROS2_BRIDGE = "ros2-bridge"


def specs(services: list[str], ranker_workers: int, rerun: str | None = None, ros2: bool = False) -> list[ProcessSpec]:
    """With `ros2`, the ROS 2 bridge takes the simulator's place (both would answer its commands)."""
    lgr = [sys.executable, "-m", "lgr_cli"]
    command = commands(os.environ.get("LGR_RANKER_URL") or DEFAULT_RANKER_URL)
    out = [ProcessSpec(name, lgr + command[name]) for name in services if not (ros2 and name == "simulator")]
    if ros2:
        out.insert(0, ProcessSpec(ROS2_BRIDGE, lgr + [ROS2_BRIDGE]))
    if "ranker" in services:
        out += [ProcessSpec(f"ranker-worker-{i}", lgr + ["ranker", "worker"]) for i in range(ranker_workers)]
    if rerun:
        out.append(ProcessSpec("rerun", lgr + ["rerun", "--sink", rerun]))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lgr up", description=__doc__)
    parser.add_argument("--services", default=",".join(SERVICES),
                        help="comma-separated subset to start (default: all five)")
    parser.add_argument("--ranker-workers", type=int, default=None,
                        help="ranker worker processes (default: 1 with LGR_REDIS_URL set, else 0)")
    parser.add_argument("--rerun", nargs="?", const="web", default=os.environ.get("LGR_RERUN") or None, metavar="SINK",
                        help="also stream everything to Rerun (default sink: web; or FILE.rrd, "
                             "rerun+http://HOST:PORT/proxy, spawn); LGR_RERUN sets the same")
    parser.add_argument("--ros2", action="store_true",
                        help="a ROS 2 robot instead of the simulator: `lgr ros2-bridge` in its place (LGR_ROS2_*)")
    args = parser.parse_args(argv)
    services = [s.strip() for s in args.services.split(",") if s.strip()]
    unknown = sorted(set(services) - set(SERVICES))
    if unknown:
        parser.error(f"unknown services {unknown}; choose from {list(SERVICES)}")
    load_service_settings(services)  # a wrong setting stops here, before any service starts
    if args.ros2:
        _load_ros2_settings(parser)
    workers = args.ranker_workers if args.ranker_workers is not None else (1 if os.environ.get("LGR_REDIS_URL") else 0)
    supervisor = Supervisor(specs(services, workers, args.rerun, args.ros2))
    settings = LgrSettings()
    listen, connect = settings.zenoh_endpoints(services[0] if services else None)
    supervisor.write(f"lgr up: zenoh {security.posture(settings, listen, connect)}")

    async def run() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await supervisor.run(stop)

    asyncio.run(run())
    return 0


def _load_ros2_settings(parser: argparse.ArgumentParser) -> None:
    try:
        bridge = settings_class(ROS2_BRIDGE)
    except ImportError:
        parser.error("--ros2 needs the lgr-ros2-bridge package (pip install -e services/ros2-bridge)")
    bridge.load()
