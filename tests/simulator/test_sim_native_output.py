"""pybullet's and its EGL plugin's C-level banners (`argv[0]=`, `GL_RENDERER=...`, `ven = ...`)
never reach the user's terminal; they are kept in the log at debug level (issue 12)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lgr_simulator.house import parse_house, read_house_json

REPO = Path(__file__).resolve().parents[2]
HOUSE = REPO / "data" / "houses" / "procthor_4room_mq1.json"
BANNER = ("argv[0]=", "GL_RENDERER", "GL_VENDOR", "ven = ", "EGL device", "Destroy EGL")


def centre_of_first_room() -> tuple[float, float]:
    house = parse_house(read_house_json(HOUSE), HOUSE.stem, str(HOUSE))
    x, z = np.asarray(house.rooms[0].polygon, dtype=float).mean(axis=0)
    return float(x), float(z)


def test_house_views_prints_only_its_own_lines(tmp_path):
    x, z = centre_of_first_room()
    result = subprocess.run([sys.executable, "-m", "lgr_cli", "house", "views", str(HOUSE), "--x", str(x), "--z", str(z),
                             "--out", str(tmp_path), "--renderer", "egl"],
                            capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stderr
    if json.loads((tmp_path / "views.json").read_text())["renderer"] != "egl":
        pytest.skip("the EGL plugin does not load on this machine")
    assert result.stdout.splitlines() == [f"wrote 8 views from ({x}, {z}) to {tmp_path} (renderer egl)"]
    assert not [b for b in BANNER if b in result.stdout + result.stderr], result.stderr


WORLD = """
import logging, sys
from lgr_simulator.config import RenderConfig, SimulatorConfig
from lgr_simulator.house import parse_house, read_house_json
from lgr_simulator.world import World

logging.basicConfig(filename=sys.argv[2], level=logging.WARNING)
logging.getLogger("lgr_simulator.world").setLevel(logging.DEBUG)
house = parse_house(read_house_json(sys.argv[1]), "house", sys.argv[1])
world = World(house, SimulatorConfig(render=RenderConfig(renderer="egl")))
try:
    print(world.renderer)
    if world.renderer == "egl":
        world.render(float(sys.argv[3]), float(sys.argv[4]), 0.0)
finally:
    world.close()
"""


def test_the_banner_is_kept_in_the_log_at_debug_level(tmp_path):
    """A World made, rendered and closed in a process of its own (whatever other tests of this
    process left running cannot print into its fds): its stdout and stderr carry none of the
    banners, its log has them at debug level."""
    log_file = tmp_path / "world.log"
    x, z = centre_of_first_room()
    result = subprocess.run([sys.executable, "-c", WORLD, str(HOUSE), str(log_file), str(x), str(z)],
                            capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stderr
    if result.stdout.split()[-1:] != ["egl"]:
        pytest.skip("the EGL plugin does not load on this machine")
    assert result.stdout.split() == ["egl"], result.stdout
    assert not [b for b in BANNER if b in result.stdout + result.stderr], result.stderr
    logged = log_file.read_text()
    assert "DEBUG" in logged and "GL_RENDERER" in logged
