"""`lgr ros2-bridge find TARGET` asks the navigator to run a search and prints its result."""

from __future__ import annotations

import asyncio
import json
import os
import sys

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.messages import NavigateCommand, NavigateResult

LGR = [sys.executable, "-m", "lgr_cli"]


async def test_find_sends_a_navigate_command_and_prints_the_result(mesh) -> None:
    navigator = Bus.open(mesh.settings("navigator", members=("finder",)))
    asked: list[NavigateCommand] = []

    async def run(command: NavigateCommand, key: str) -> NavigateResult:
        asked.append(command)
        return NavigateResult(episode_id=command.episode_id, policy=command.policy, stop_reason="target_reached",
                              viewpoints=3)

    navigator.queryable(keys.navigator("run", "robot0"), NavigateCommand, run)
    env = {**os.environ, **mesh.env("finder")}
    try:
        process = await asyncio.create_subprocess_exec(*LGR, "ros2-bridge", "find", "sofa", "--max-viewpoints", "9",
                                                       env=env, stdout=asyncio.subprocess.PIPE)
        out, _ = await asyncio.wait_for(process.communicate(), 60)
    finally:
        navigator.close()
    assert process.returncode == 0
    printed = json.loads(out)
    assert printed["stop_reason"] == "target_reached" and printed["viewpoints"] == 3
    assert asked[0].target == "sofa" and asked[0].max_viewpoints == 9 and asked[0].episode_id.startswith("ros2-")


async def test_find_without_a_navigator_says_so(mesh) -> None:
    env = {**os.environ, **mesh.env("finder", members=("nobody",))}
    process = await asyncio.create_subprocess_exec(*LGR, "ros2-bridge", "find", "sofa", "--connect-timeout-s", "1",
                                                   env=env, stderr=asyncio.subprocess.PIPE)
    _, err = await asyncio.wait_for(process.communicate(), 60)
    assert process.returncode == 2 and b"no answer on lgr/robot0/navigator/run" in err
