"""One RobotSpec: every service's default of the robot's numbers is read from it, and a missing
bumper contact is guessed by one rule."""

from __future__ import annotations

import math

import pytest

from lgr_common.messages import CellState, PoseMessage, RobotPose
from lgr_common.robot import ROBOT, RobotSpec, bumper_contact
from lgr_mapper.config import MapperConfig
from lgr_mapper.core import MapperCore
from lgr_navigator.config import NavigatorConfig
from lgr_navigator.settings import NavigatorSettings
from lgr_simulator.config import RenderConfig, SimulatorConfig
from lgr_simulator.settings import SimulatorSettings


def test_every_service_defaults_to_the_one_robot(monkeypatch) -> None:
    for name in [n for n in __import__("os").environ if n.startswith("LGR_")]:
        monkeypatch.delenv(name)
    sim, render = SimulatorConfig(), RenderConfig()
    assert (sim.robot_radius_m, sim.robot_height_m, sim.success_distance_m) == (
        ROBOT.radius_m, ROBOT.height_m, ROBOT.success_distance_m)
    assert (render.width, render.height, render.hfov_deg, render.camera_height_m, render.depth_min_m,
            render.depth_max_m) == (ROBOT.camera_width, ROBOT.camera_height, ROBOT.camera_hfov_deg,
                                    ROBOT.camera_height_m, ROBOT.depth_min_m, ROBOT.depth_max_m)
    assert MapperConfig().robot_radius_m == ROBOT.radius_m
    assert (NavigatorConfig().robot_radius_m, NavigatorConfig().success_distance_m) == (
        ROBOT.radius_m, ROBOT.success_distance_m)
    assert SimulatorSettings().config() == SimulatorConfig()


def test_a_setting_still_overrides_one_service(monkeypatch) -> None:
    monkeypatch.setenv("LGR_SIM_ROBOT_RADIUS_M", "0.25")
    monkeypatch.setenv("LGR_NAVIGATOR_ROBOT_RADIUS_M", "0.2")
    assert SimulatorSettings().config().robot_radius_m == 0.25
    assert NavigatorSettings().config().robot_radius_m == 0.2


def test_an_inconsistent_robot_is_refused() -> None:
    with pytest.raises(ValueError, match="depth_min_m"):
        RobotSpec(depth_min_m=6.0)
    with pytest.raises(ValueError, match="positive"):
        RobotSpec(radius_m=0.0)


@pytest.mark.parametrize("yaw", [0.0, 90.0, 225.0])
def test_the_bumper_touches_on_the_body_edge_straight_ahead(yaw: float) -> None:
    pose = RobotPose(x=1.0, z=2.0, yaw_deg=yaw)
    x, z = bumper_contact(pose)
    assert math.dist((x, z), (1.0, 2.0)) == pytest.approx(ROBOT.radius_m)
    assert (x - 1.0, z - 2.0) == pytest.approx((ROBOT.radius_m * math.sin(math.radians(yaw)),
                                                 ROBOT.radius_m * math.cos(math.radians(yaw))))


def test_the_mapper_marks_a_guessed_contact_where_the_rule_puts_it() -> None:
    """A bump without a contact point: the mapper marks the cell `bumper_contact` names."""
    core = MapperCore(MapperConfig(), "robot0", "ep")
    pose = RobotPose(x=0.0, z=0.0, yaw_deg=90.0)
    core.on_pose(PoseMessage(robot_id="robot0", episode_id="ep", pose=pose, bumped=True))
    frame = core.occupancy.frame
    assert frame is not None
    x, z = bumper_contact(pose, MapperConfig().robot_radius_m)
    row, col = frame.to_cell(x, z)
    assert core.occupancy.states()[row, col] == CellState.OCCUPIED
    beyond = frame.to_cell(x + 2 * MapperConfig().bump_radius_m + frame.resolution, z)
    assert core.occupancy.states()[beyond] != CellState.OCCUPIED
