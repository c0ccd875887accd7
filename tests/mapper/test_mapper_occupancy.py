"""The occupancy grid from synthetic depth: walls, the obstacle band, no-return pixels, bumper
contacts, growth, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from lgr_common.errors import ContractError
from lgr_common.geometry import camera_to_world
from lgr_common.imaging import encode_depth, encode_rgb
from lgr_common.messages import CellState, EncodedImage, PoseMessage, RobotPose, View, ViewsMessage
from lgr_common.robot import ROBOT
from mapper_scenes import CAMERA_HEIGHT, Box, intrinsics, render_depth, room, views_message

from lgr_mapper.config import MapperConfig
from lgr_mapper.core import MapperCore

WALL_Z = 2.0  # a wall 2 m ahead of a robot at the origin facing +z


def _state_at(core: MapperCore, x: float, z: float) -> CellState:
    frame = core.occupancy.frame
    return CellState(int(core.occupancy.states()[frame.to_cell(x, z)]))


def _one_view(depth: np.ndarray, heading: float = 0.0, x: float = 0.0, z: float = 0.0) -> ViewsMessage:
    intr = intrinsics()
    transform = camera_to_world((x, CAMERA_HEIGHT, z), heading)
    view = View(index=0, heading_deg=heading, intrinsics=intr, camera_to_world=transform.ravel().tolist(),
                rgb=encode_rgb(np.zeros((intr.height, intr.width, 3), np.uint8)), depth=encode_depth(depth))
    return ViewsMessage(robot_id="robot0", episode_id="e1", viewpoint=0, pose=RobotPose(x=x, z=z), views=[view])


def _integrate(views: ViewsMessage, config: MapperConfig | None = None) -> MapperCore:
    core = MapperCore(config or MapperConfig(), "robot0", "e1")
    core.integrate(views, None)
    return core


def test_a_wall_at_a_known_distance_is_occupied_and_the_cells_before_it_free():
    wall = [Box(-3.0, 3.0, 0.0, 2.5, WALL_Z + 0.003, WALL_Z + 0.2)]  # face just inside a cell
    views = views_message(wall, 0.0, 0.0, headings=[0.0], ceiling=None)
    core = _integrate(views)
    frame = core.occupancy.frame
    states = core.occupancy.states()
    half_width = np.tan(np.radians(20.0)) * WALL_Z  # inside the 45° view, away from its edges
    xs = np.arange(-half_width, half_width, 0.05)
    wall_row = frame.to_cell(0.0, WALL_Z + 0.003)[0]
    cols = frame.to_cell(xs, np.full_like(xs, WALL_Z))[1]
    assert (states[wall_row, cols] == CellState.OCCUPIED).all()
    # Every cell between the robot's body and the wall, along the view's axis, is free.
    for z in np.arange(0.2, WALL_Z - 0.06, 0.05):
        assert _state_at(core, 0.0, z) == CellState.FREE, z
    # Behind the wall and behind the camera nothing is known.
    assert _state_at(core, 0.0, WALL_Z + 0.5) == CellState.UNKNOWN
    assert _state_at(core, 0.0, -1.0) == CellState.UNKNOWN
    # Only the wall is occupied: every occupied cell lies on the wall's face.
    occupied_rows, _ = np.nonzero(states == CellState.OCCUPIED)
    assert set(occupied_rows) == {wall_row}


def test_rays_that_escape_free_space_up_to_the_range():
    views = views_message([], 0.0, 0.0, headings=[0.0], ceiling=None)  # open floor: no return at the horizon
    core = _integrate(views)
    assert _state_at(core, 0.0, 4.9) == CellState.FREE
    assert _state_at(core, 0.0, 5.1) == CellState.UNKNOWN
    assert not (core.occupancy.states() == CellState.OCCUPIED).any()  # the floor is no obstacle


def test_a_column_without_any_return_frees_nothing():
    depth = np.full((240, 320), np.nan)
    depth[:, :160] = 2.0  # the left half sees a wall, the right half returns nothing at all
    core = _integrate(_one_view(depth))
    assert _state_at(core, -0.2, 1.5) == CellState.FREE
    assert _state_at(core, 0.3, 1.5) == CellState.UNKNOWN


def test_only_points_in_the_obstacle_band_are_obstacles():
    flat = Box(-0.5, 0.5, 0.0, 0.05, 2.0, 2.5)  # 5 cm high: below the band, driven over
    low = Box(-0.5, 0.5, 0.0, 0.3, 3.5, 3.8)  # 30 cm high: an obstacle
    core = _integrate(views_message([flat, low], 0.0, 0.0, headings=[0.0]))
    states = core.occupancy.states()
    frame = core.occupancy.frame
    rows, cols = np.nonzero(states == CellState.OCCUPIED)
    x, z = frame.to_world(rows, cols)
    assert len(rows) > 0
    assert (z >= 3.45).all() and (z <= 3.85).all()  # all on the low box, none on the flat one or the ceiling


def test_a_bumper_contact_is_occupied_and_no_free_ray_erases_it():
    core = _integrate(views_message([], 0.0, 0.0, ceiling=None))
    assert _state_at(core, 0.0, 1.0) == CellState.FREE
    core.on_pose(PoseMessage(robot_id="robot0", episode_id="e1", pose=RobotPose(x=0.0, z=0.75, yaw_deg=0.0),
                             bumped=True, contact_xz=(0.0, 1.0)))
    assert _state_at(core, 0.0, 1.0) == CellState.OCCUPIED
    core.integrate(views_message([], 0.0, 0.0, viewpoint=1, ceiling=None), None)
    assert _state_at(core, 0.0, 1.0) == CellState.OCCUPIED
    # Without a contact point, the contact is straight ahead of the robot's heading (90° = +x), on
    # the body's edge (`lgr_common.robot.bumper_contact`, the navigator's rule too).
    core.on_pose(PoseMessage(robot_id="robot0", episode_id="e1", pose=RobotPose(x=1.0, z=0.0, yaw_deg=90.0),
                             bumped=True))
    assert _state_at(core, 1.0 + ROBOT.radius_m, 0.0) == CellState.OCCUPIED


def test_the_grid_grows_and_keeps_what_it_knew():
    scene = room(14.0, 3.0)
    core = _integrate(views_message(scene, 1.5, 1.5))
    before = core.occupancy.frame
    known = {(x, z): _state_at(core, x, z) for x in np.arange(0.2, 4.0, 0.3) for z in np.arange(0.2, 2.8, 0.3)}
    core.integrate(views_message(scene, 12.5, 1.5, viewpoint=1), None)
    after = core.occupancy.frame
    assert after.cols > before.cols
    assert round(after.origin_x / after.resolution, 9).is_integer()  # origins stay on whole cells
    for (x, z), state in known.items():
        if state != CellState.UNKNOWN and x < 7.0:  # far from what the second viewpoint saw
            assert _state_at(core, x, z) == state
    assert _state_at(core, 13.5, 1.5) == CellState.FREE


def test_corrupt_depth_is_a_contract_error_and_changes_nothing():
    views = views_message([], 0.0, 0.0, headings=[0.0, 90.0])
    broken = views.views[1].model_copy(update={"depth": EncodedImage(kind="depth_mm16", format="png", width=320,
                                                                     height=240, data=b"not a png")})
    views = views.model_copy(update={"views": [views.views[0], broken]})
    core = MapperCore(MapperConfig(), "robot0", "e1")
    with pytest.raises(ContractError, match="corrupt"):
        core.integrate(views, None)
    assert core.viewpoints == 0 and core.occupancy.frame is None


def test_a_camera_pose_that_is_not_rigid_is_rejected():
    views = views_message([], 0.0, 0.0, headings=[0.0])
    skewed = views.views[0].model_copy(update={"camera_to_world": [2.0] + views.views[0].camera_to_world[1:]})
    with pytest.raises(ContractError, match="rigid"):
        MapperCore(MapperConfig(), "robot0", "e1").integrate(views.model_copy(update={"views": [skewed]}), None)


def test_depth_beyond_the_configured_range_is_not_trusted():
    depth = render_depth(camera_to_world((0.0, CAMERA_HEIGHT, 0.0), 0.0), intrinsics(),
                         [Box(-3.0, 3.0, 0.0, 2.5, 4.0, 4.2)], ceiling=None)
    core = _integrate(_one_view(depth), MapperConfig(max_range_m=3.0))
    assert not (core.occupancy.states() == CellState.OCCUPIED).any()  # the wall at 4 m is beyond 3 m
    assert _state_at(core, 0.0, 2.9) == CellState.FREE
    assert _state_at(core, 0.0, 3.2) == CellState.UNKNOWN
