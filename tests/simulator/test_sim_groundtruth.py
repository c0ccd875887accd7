"""Ground truth: navigable grid, geodesic distances, unreachable rooms, success and episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from lgr_common.errors import HouseError
from lgr_simulator import SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house, read_house_json

from tests.simulator.conftest import BIG_HOUSE, SMALL_HOUSE
from tests.simulator.houses import l_corridor, two_rooms

CELL = 0.05


def truth(data, **config) -> GroundTruth:
    return GroundTruth(parse_house(data, "test"), SimulatorConfig(**config))


def around_corner(a, b, corner, radius) -> float:
    """Shortest path from a to b around a disc of `radius` at `corner`: tangent, arc, tangent."""
    a, b, o = np.array(a), np.array(b), np.array(corner)
    da, db = np.linalg.norm(a - o), np.linalg.norm(b - o)
    # The free side of the L's inner corner spans 270 degrees from -x round to +z.
    angle_a = math.atan2(*(a - o)[::-1]) % (2 * math.pi)
    angle_b = math.atan2(*(b - o)[::-1]) % (2 * math.pi) + 2 * math.pi
    arc = (angle_b - angle_a) - math.acos(radius / da) - math.acos(radius / db)
    return math.sqrt(da**2 - radius**2) + math.sqrt(db**2 - radius**2) + radius * arc


def test_geodesic_on_an_l_shaped_corridor_equals_the_analytic_length_within_a_cell():
    # Walls of (almost) no thickness: the free space is the corridor shrunk by the robot radius,
    # its inner corner rounded about the corridor's corner (5.4, 0.6).
    gt = truth(l_corridor(6.0, 0.6), wall_thickness_m=1e-4)
    start, goal = (0.525, 0.325), (5.725, 5.525)
    expected = around_corner(start, goal, (5.4, 0.6), 0.18)
    assert gt.geodesic(start, goal) == pytest.approx(expected, abs=CELL)
    assert gt.geodesic(goal, start) == pytest.approx(expected, abs=CELL)


def test_a_straight_corridor_is_measured_exactly():
    gt = truth(l_corridor(6.0, 0.6), wall_thickness_m=1e-4)
    assert gt.geodesic((0.525, 0.325), (4.525, 0.325)) == pytest.approx(4.0, abs=1e-9)


def test_navigable_cells_are_exactly_the_free_robot_positions():
    gt = truth(read_house_json(SMALL_HOUSE))
    rng = np.random.default_rng(3)
    rows = rng.integers(0, gt.frame.rows, 400)
    cols = rng.integers(0, gt.frame.cols, 400)
    for r, c in zip(rows, cols):
        assert gt.navigable[r, c] == gt.plan.is_free(*gt.frame.to_world(r, c))


def test_a_room_without_a_door_is_reported_unreachable():
    assert [r.room_type for r in truth(two_rooms(door=False)).unreachable_rooms()] == ["Bathroom"]
    assert truth(two_rooms(door=True)).unreachable_rooms() == []


def test_success_region_and_distance_to_it():
    gt = truth(two_rooms(door=True))
    toilet = gt.instances_of("Toilet")[0]
    assert toilet.room_type == "Bathroom" and toilet.label == "toilet"
    region = gt.success_region("Toilet")
    rows, cols = np.nonzero(region)
    x, z = gt.frame.to_world(rows, cols)
    assert all(gt.footprint_distance(xi, zi, "Toilet") <= 1.0 for xi, zi in zip(x, z))
    assert gt.is_success(6.0, 2.9, "Toilet") and gt.distance_to_success(6.0, 2.9, "Toilet") == 0.0
    # From the living room the way runs through the door at x = 4, z in [1.5, 2.5].
    far = gt.distance_to_success(1.0, 2.0, "Toilet")
    assert 3.5 < far < 6.0
    assert math.isinf(truth(two_rooms(door=False)).distance_to_success(1.0, 2.0, "Toilet"))


def test_an_instance_field_is_the_type_field_when_the_type_has_one_instance():
    gt = truth(two_rooms(door=True))
    (toilet,) = gt.instances_of("Toilet")
    one, every = gt.instance_field(toilet), gt.distance_field("Toilet")
    assert np.array_equal(np.isfinite(one), np.isfinite(every))
    assert np.allclose(one[np.isfinite(one)], every[np.isfinite(every)])
    assert gt.instance_field(toilet) is one  # cached


@pytest.mark.parametrize("path", [BIG_HOUSE, SMALL_HOUSE])
def test_example_houses_have_every_room_reachable(path):
    gt = truth(read_house_json(path))
    assert gt.unreachable_rooms() == []
    assert gt.navigable_area_m2 > 10


def test_episodes_are_deterministic_far_enough_and_extend_each_other():
    gt = truth(read_house_json(BIG_HOUSE))
    first = gt.episodes("big", 12, seed=5)
    assert first == gt.episodes("big", 12, seed=5)
    assert gt.episodes("big", 5, seed=5) == first[:5]
    assert first != gt.episodes("big", 12, seed=6)
    assert len({e.episode_id for e in first}) == 12 and first[3].episode_id == "big-s5-e003"
    for episode in first:
        assert episode.shortest_path_m >= 3.0
        assert gt.plan.is_free(episode.start.x, episode.start.z)
        assert episode.target_type in gt.target_types()
        assert gt.distance_to_success(episode.start.x, episode.start.z, episode.target_type) == pytest.approx(
            episode.shortest_path_m)
    assert set(gt.target_types()) <= {"Bed", "Chair", "HousePlant", "Sofa", "Television", "Toilet"}


def test_episodes_of_a_house_with_no_far_target_are_an_error():
    with pytest.raises(HouseError, match="no target type"):
        truth(two_rooms()).episodes("two", 3, seed=0, min_geodesic_m=50.0)


def test_start_pose_sampler_is_seeded_and_valid():
    gt = truth(read_house_json(SMALL_HOUSE))
    poses = gt.sample_poses(20, seed=1)
    assert poses == gt.sample_poses(20, seed=1) != gt.sample_poses(20, seed=2)
    assert all(gt.plan.is_free(p.x, p.z) for p in poses)
