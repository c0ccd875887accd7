"""Sensing: metric depth, back-projection, segmentation ids and the world's axes, per renderer."""

from __future__ import annotations

import numpy as np
import pytest
from lgr_common import imaging
from lgr_common.geometry import backproject
from lgr_common.messages import HouseRef
from lgr_simulator import RenderConfig, Simulator, SimulatorConfig

from tests.simulator.conftest import reset_inline
from tests.simulator.houses import obj, single_room, two_rooms

WALL_FACE_X = 6.0 - 0.025  # the room's east wall, half its 5 cm thickness inside the room


@pytest.fixture(params=["egl", "tiny"])
def renderer_sim(request):
    simulator = Simulator("robot0", SimulatorConfig(render=RenderConfig(renderer=request.param)))
    yield simulator
    simulator.close()


def _require(simulator: Simulator, renderer: str) -> None:
    if simulator.renderer != renderer:
        pytest.skip(f"the {renderer} renderer is not available here")


@pytest.mark.parametrize("x", [3.0, 5.0])
def test_depth_of_a_wall_at_a_known_distance_is_right_to_a_centimetre(renderer_sim, request, x):
    reset_inline(renderer_sim, single_room(), x, 2.0)
    _require(renderer_sim, request.node.callspec.params["renderer_sim"])
    frame = renderer_sim.render(x, 2.0, 90.0)  # facing +x
    upper = frame.depth_m[: frame.depth_m.shape[0] // 2]  # above the horizon: all wall
    assert np.isfinite(upper).all()
    assert np.abs(upper - (WALL_FACE_X - x)).max() < 0.01


def test_backprojected_pixels_land_on_the_wall_and_the_floor(renderer_sim, request):
    reset_inline(renderer_sim, single_room(), 3.0, 2.0)
    _require(renderer_sim, request.node.callspec.params["renderer_sim"])
    views = renderer_sim.views_at(3.0, 2.0)
    east = views.views[2]  # heading 90
    assert east.heading_deg == 90.0
    depth = imaging.decode_depth(east.depth)
    points = backproject(depth, east.intrinsics, east.camera_to_world)
    assert len(points) > 0.9 * depth.size
    on_wall = np.abs(points[:, 0] - WALL_FACE_X) < 0.01
    on_floor = np.abs(points[:, 1]) < 0.01
    assert (on_wall | on_floor).mean() > 0.99
    assert on_floor.sum() > 100


def test_depth_beyond_the_sensor_range_is_no_return(renderer_sim, request):
    reset_inline(renderer_sim, single_room(width=12.0, depth=12.0), 1.0, 6.0)
    _require(renderer_sim, request.node.callspec.params["renderer_sim"])
    frame = renderer_sim.render(1.0, 6.0, 90.0)  # every wall ahead is more than 5 m away
    upper = frame.depth_m[: frame.depth_m.shape[0] // 3]
    assert np.isnan(upper).all()
    views = renderer_sim.views_at(1.0, 6.0)
    assert np.isnan(imaging.decode_depth(views.views[2].depth)[:40]).all()


def test_an_object_renders_where_camera_to_world_says_with_its_instance_id(renderer_sim, request):
    # Facing +x, the camera's right is world -z: the fridge (z = 1.2) is right of centre and
    # the plant on the floor (z = 2.8) left of it.
    fridge = obj("0|0", "Fridge_5", 4.5, 0.8463, 1.2, 0)
    plant = obj("0|1", "Houseplant_4", 4.5, 0.2349, 2.8, 0)
    reset_inline(renderer_sim, single_room(objects=[fridge, plant]), 1.0, 2.0)
    _require(renderer_sim, request.node.callspec.params["renderer_sim"])
    view = renderer_sim.views_at(1.0, 2.0).views[2]
    ids = imaging.decode_instances(view.instances)
    assert view.instance_labels == {1: "Fridge", 2: "HousePlant"}
    cols_fridge = np.nonzero(ids == 1)[1]
    cols_plant = np.nonzero(ids == 2)[1]
    assert cols_fridge.mean() > view.intrinsics.cx > cols_plant.mean()
    depth = imaging.decode_depth(view.depth)
    rows, cols = np.nonzero(ids == 1)
    points = backproject(depth, view.intrinsics, view.camera_to_world, (rows, cols))
    half = np.array([0.8535, 1.6926, 0.7064]) / 2 + 0.01
    assert (np.abs(points - np.array([4.5, 0.8463, 1.2])) <= half).all()


def test_renders_are_deterministic_and_renderers_agree_on_geometry():
    house = single_room(objects=[obj("0|0", "Fridge_5", 4.5, 0.8463, 1.2, 30)])
    frames = []
    for renderer in ("egl", "tiny", "egl"):
        simulator = Simulator("robot0", SimulatorConfig(render=RenderConfig(renderer=renderer)))
        reset_inline(simulator, house, 1.5, 2.0)
        frames.append(simulator.render(1.5, 2.0, 80.0))
        simulator.close()
    first, tiny, again = frames
    assert np.array_equal(first.rgb, again.rgb) and np.array_equal(first.instances, again.instances)
    both = np.isfinite(first.depth_m) & np.isfinite(tiny.depth_m)
    assert np.abs(first.depth_m[both] - tiny.depth_m[both]).max() < 0.005
    assert (first.instances != tiny.instances).mean() < 0.005


def test_instance_ids_stay_right_in_houses_of_hundreds_of_objects():
    # More objects than one pybullet body can tell apart in its segmentation (255 links).
    grid = [obj(f"0|{i}", "Fridge_5", 0.6 + (i % 20) * 0.95, 0.8463, 0.6 + (i // 20) * 0.95) for i in range(400)]
    top_down = RenderConfig(renderer="tiny", pitch_deg=-89, camera_height_m=12.0, hfov_deg=110, depth_max_m=20.0)
    simulator = Simulator("robot0", SimulatorConfig(render=top_down))
    try:
        simulator.load_house(HouseRef(house_id="crowded", house=single_room(width=19.5, depth=19.5, objects=grid)))
        view = simulator.views_at(9.75, 9.75).views[0]
    finally:
        simulator.close()
    ids = imaging.decode_instances(view.instances)
    seen = set(np.unique(ids)) - {0}
    assert max(seen) > 300 and seen == set(view.instance_labels)
    depth = imaging.decode_depth(view.depth)
    for instance in sorted(seen)[::25]:
        rows, cols = np.nonzero(ids == instance)
        points = backproject(depth, view.intrinsics, view.camera_to_world, (rows, cols))
        centre = grid[instance - 1]["position"]
        assert np.abs(np.median(points[:, [0, 2]], axis=0) - (centre["x"], centre["z"])).max() < 0.45


def test_a_robot_that_switches_houses_renders_each_as_when_it_was_alone():
    """pybullet's EGL plugin makes its context current only when it loads: a second EGL world on
    the thread used to turn the first one's renders into an empty image, then SIGSEGV in
    getCameraImage a few house changes later. Rendering a house again after others must give
    the same frame as rendering it first."""
    houses = [single_room(objects=[obj("0|0", "Fridge_5", 4.5, 0.8463, 1.2, 30)]),
              single_room(width=5.0, depth=5.0, objects=[obj("0|1", "Toilet_2", 3.6, 0.47, 3.6, 180)]),
              two_rooms()]
    simulator = Simulator("robot0", SimulatorConfig(render=RenderConfig(renderer="egl")))
    try:
        frames = []
        for i in (0, 1, 2, 0, 2, 1, 0):
            simulator.load_house(HouseRef(house_id=f"house{i}", house=houses[i]))
            _require(simulator, "egl")
            frames.append((i, simulator.render(1.5, 2.0, 80.0)))
    finally:
        simulator.close()
    first = {}
    for i, frame in frames:
        first.setdefault(i, frame)
        assert np.array_equal(frame.rgb, first[i].rgb) and np.array_equal(frame.instances, first[i].instances)
        assert np.isfinite(frame.depth_m).any()


def test_a_new_egl_world_closes_the_threads_previous_one():
    from lgr_simulator.house import parse_house
    from lgr_simulator.world import World

    config = SimulatorConfig(render=RenderConfig(renderer="egl"))
    first = World(parse_house(single_room(), "a"), config)
    second = World(parse_house(single_room(width=5.0), "b"), config)
    try:
        if first.renderer != "egl":
            pytest.skip("the egl renderer is not available here")
        assert first.closed  # the second world closed it: one EGL context per thread
        with pytest.raises(RuntimeError, match="EGL context is not current"):
            first.render(1.5, 2.0, 80.0)
        assert np.isfinite(second.render(1.5, 2.0, 80.0).depth_m).any()
    finally:
        second.close()
        first.close()
