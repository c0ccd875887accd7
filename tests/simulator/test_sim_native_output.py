"""pybullet's and its EGL plugin's C-level banners (`argv[0]=`, `GL_RENDERER=...`, `ven = ...`)
never reach the user's terminal; they are kept in the log at debug level (issue 12)."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lgr_simulator.config import RenderConfig, SimulatorConfig
from lgr_simulator.house import parse_house, read_house_json
from lgr_simulator.world import World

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


def test_the_banner_is_kept_in_the_log_at_debug_level(caplog, capfd):
    house = parse_house(read_house_json(HOUSE), HOUSE.stem, str(HOUSE))
    with caplog.at_level(logging.DEBUG, logger="lgr_simulator.world"):
        world = World(house, SimulatorConfig(render=RenderConfig(renderer="egl")))
        try:
            if world.renderer != "egl":
                pytest.skip("the EGL plugin does not load on this machine")
            world.render(*centre_of_first_room(), 0.0)
        finally:
            world.close()
    out, err = capfd.readouterr()
    assert not [b for b in BANNER if b in out + err]
    logged = " ".join(r.getMessage() for r in caplog.records if r.levelno == logging.DEBUG)
    assert "GL_RENDERER" in logged
