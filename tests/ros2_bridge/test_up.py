"""`lgr up --ros2`: the bridge runs in the simulator's place, supervised like the others."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time

import zenoh

from lgr_cli.up import specs

from tests.conftest import free_port, processes_with_env

LGR = [sys.executable, "-m", "lgr_cli"]


def test_ros2_puts_the_bridge_in_the_simulators_place() -> None:
    names = [spec.name for spec in specs(["simulator", "perception", "mapper", "ranker", "navigator"], 0, ros2=True)]
    assert names == ["ros2-bridge", "perception", "mapper", "ranker", "navigator"]
    bridge = specs(["navigator"], 0, ros2=True)[0]
    assert bridge.argv[-1] == "ros2-bridge"
    assert "simulator" in [spec.name for spec in specs(["simulator"], 0)]


def test_a_wrong_ros2_setting_stops_up_before_anything_starts(local_stack_env) -> None:
    env = {**local_stack_env, "LGR_ROS2_DISTRO": "noetic"}
    result = subprocess.run(LGR + ["up", "--ros2"], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "LGR_ROS2_DISTRO='noetic'" in result.stderr


def test_up_ros2_runs_a_healthy_bridge_connected_to_the_robots_router(local_stack_env) -> None:
    port = free_port()
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    config.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(config)  # the robot's rmw_zenohd
    tokens: list[str] = []
    router.liveliness().declare_subscriber("@ros2_lv/0/**", lambda s: tokens.append(str(s.key_expr)))
    env = {**local_stack_env, "LGR_ROS2_CONNECT": f"tcp/127.0.0.1:{port}"}
    marker = f"LGR_TEST_STACK={env['LGR_TEST_STACK']}"
    up = subprocess.Popen(LGR + ["up", "--ros2", "--services", "navigator"], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 90
        status = None
        while time.monotonic() < deadline:
            status = subprocess.run(LGR + ["status", "--wait", "2", "--service", "ros2-bridge"], env=env,
                                    capture_output=True, text=True, timeout=60)
            if status.returncode == 0 and any("/NN/%/%/lgr_bridge" in t for t in tokens):
                break
            time.sleep(0.5)
        assert status is not None and status.returncode == 0, status.stdout if status else ""
        assert status.stdout.split()[:2] == ["ros2-bridge", "ok"]
        assert any("/MP/%/%/lgr_bridge/%lgr%map/nav_msgs::msg::dds_::OccupancyGrid_/RIHS01_" in t for t in tokens)
    finally:
        up.send_signal(signal.SIGTERM)
        output, _ = up.communicate(timeout=60)
        router.close()
    assert up.returncode == 0
    assert re.search(r"^ros2-bridge\s+\| stopped \(code 0\)$", output, re.M), output[-3000:]
    assert not re.search(r"^simulator\s+\|", output, re.M)
    time.sleep(0.5)
    assert processes_with_env(marker) == []
