"""What the fault-tolerance tests share: a local stack (`lgr up`) on ports of its own, a watcher
of every service's heartbeats, and `lgr eval --mode services` as a subprocess."""

from __future__ import annotations

import asyncio
import json
import os
import sys
import time
from pathlib import Path

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.messages import Health
from lgr_common.settings import LgrSettings

from lgr_cli.stack import LocalStack, private_env

REPO = Path(__file__).resolve().parents[2]
HOUSE = REPO / "data" / "houses" / "procthor_kitchen_living_mq8.json"
LARGER_HOUSE = REPO / "data" / "houses" / "procthor_4room_mq1.json"


def stack_env(**extra: str) -> dict[str, str]:
    env = private_env()
    env.update(extra)
    return env


class Heartbeats:
    """The newest heartbeat of every (service, pid) on the stack's bus."""

    def __init__(self, env: dict[str, str]) -> None:
        settings = LgrSettings(zenoh_base_port=int(env["LGR_ZENOH_BASE_PORT"]))
        self.bus = Bus.open(settings)
        self.latest: dict[tuple[str, int], Health] = {}
        self._subscription = self.bus.subscribe(keys.health("*", "*"), Health, latest=False, capacity=4096)
        self._task = asyncio.create_task(self._collect())

    async def _collect(self) -> None:
        async for received in self._subscription:
            beat = received.message
            self.latest[(beat.service, beat.pid)] = beat

    def of(self, service: str) -> list[Health]:
        """The live processes of a service (heartbeat in the last 3 s), newest first."""
        now = time.time()
        beats = [b for (s, _), b in self.latest.items() if s == service and now - b.time < 3 * b.interval_s]
        return sorted(beats, key=lambda b: b.started_at, reverse=True)

    def counter(self, service: str, name: str) -> float:
        """A counter summed over the live processes of a service (over all its labels)."""
        return sum(v for b in self.of(service) for k, v in b.counters.items() if k.split("{")[0] == name)

    async def until(self, predicate, timeout_s: float = 120.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}")
            await asyncio.sleep(0.2)

    def close(self) -> None:
        self._task.cancel()
        self.bus.close()


async def start_eval(env: dict[str, str], out: Path, episodes: int = 1, policies: str = "lgr-fused",
                     *extra: str, house: Path = HOUSE) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "lgr_cli", "eval", "--mode", "services", "--house", str(house),
        "--episodes", str(episodes), "--policies", policies, "--seed", "0", "--out", str(out), "--pictures", "0",
        *extra, env=env, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)


async def finish_eval(process: asyncio.subprocess.Process, out: Path, timeout_s: float = 600.0) -> dict:
    output, _ = await asyncio.wait_for(process.communicate(), timeout_s)
    assert process.returncode == 0, output.decode(errors="replace")[-4000:]
    return json.loads((out / "results.json").read_text())



