"""`lgr status`: one line per service from its heartbeat; exit 0 only when all five are healthy.

A service is healthy when its last heartbeat is fresh (younger than three of its periods) and
says `ok`. `--here` only counts heartbeats from processes on this host (a container's own
service, for its healthcheck).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import socket
import time

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.messages import Health
from lgr_common.settings import LgrSettings


def healthy(health: Health | None, now: float) -> bool:
    return health is not None and health.status == "ok" and now - health.time < 3 * health.interval_s


def line(service: str, health: Health | None, now: float) -> str:
    if health is None:
        return f"{service:<11} missing   no heartbeat"
    state = health.status if now - health.time < 3 * health.interval_s else "stale"
    text = (f"{service:<11} {state:<9} v{health.version}  pid {health.pid}  up {now - health.started_at:.0f}s"
            f"  last {now - health.time:.1f}s ago")
    return text + (f"  ({health.detail})" if health.detail else "")


async def collect(settings: LgrSettings, wait_s: float, services: tuple[str, ...] = keys.SERVICES,
                  host: str | None = None) -> dict[str, Health]:
    """Latest heartbeat per service seen within `wait_s` (returns early once all are ok); with
    `host`, only heartbeats from that host."""
    bus = Bus.open(settings)
    seen: dict[str, Health] = {}
    try:
        subscription = bus.subscribe(keys.health("*", settings.robot_id), Health)

        async def gather() -> None:
            async for received in subscription:
                if host is not None and received.message.host != host:
                    continue
                seen[received.message.service] = received.message
                now = time.time()
                if all(healthy(seen.get(s), now) for s in services):
                    return

        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(gather(), wait_s)
    finally:
        bus.close()
    return seen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lgr status", description=__doc__)
    parser.add_argument("--wait", type=float, default=3.0, help="seconds to listen for heartbeats")
    parser.add_argument("--service", action="append", help="only these services (repeatable)")
    parser.add_argument("--here", action="store_true", help="only heartbeats from processes on this host")
    parser.add_argument("--json", action="store_true", help="print the heartbeats as JSON")
    args = parser.parse_args(argv)
    services = tuple(args.service or keys.SERVICES)
    seen = asyncio.run(collect(LgrSettings.load(), args.wait, services, socket.gethostname() if args.here else None))
    now = time.time()
    if args.json:
        print(json.dumps({s: (seen[s].model_dump() if s in seen else None) for s in services}, indent=2))
    else:
        for service in services:
            print(line(service, seen.get(service), now))
    return 0 if all(healthy(seen.get(s), now) for s in services) else 1
