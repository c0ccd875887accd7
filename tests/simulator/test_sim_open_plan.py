"""Open-plan rooms: ProcTHOR's `"empty": true` wall sides are no wall at all (issue 12, item 1)."""

from __future__ import annotations

import numpy as np
import pytest
from lgr_simulator import SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house, read_house_json

from tests.conftest import HOUSES
from tests.simulator.conftest import reset_inline
from tests.simulator.houses import _shared_sides, open_plan

OPEN_PLAN_HOUSES = ["procthor_4room_zg0.json", "procthor_4room_zg4.json", "procthor_4room_zg5.json",
                    "procthor_4room_zg7.json"]


def test_the_fixture_really_marks_the_shared_segment_empty():
    data = open_plan()
    assert len(_shared_sides(data)) == 2
    assert sum(bool(w.get("empty")) for w in data["walls"]) == 2


def test_an_empty_wall_is_not_imported():
    walled, opened = parse_house(open_plan(empty=False), "w"), parse_house(open_plan(), "o")
    on_segment = [w for w in walled.walls if abs(w.a[0] - 4.0) < 1e-6 and abs(w.b[0] - 4.0) < 1e-6]
    assert len(on_segment) == 1
    assert len(opened.walls) == len(walled.walls) - 1
    assert not any(abs(w.a[0] - 4.0) < 1e-6 and abs(w.b[0] - 4.0) < 1e-6 for w in opened.walls)


def test_rooms_on_both_sides_of_an_empty_wall_are_connected():
    config = SimulatorConfig()
    assert [r.room_type for r in GroundTruth(parse_house(open_plan(empty=False), "w"), config).unreachable_rooms()] \
        == ["Bathroom"]
    gt = GroundTruth(parse_house(open_plan(), "o"), config)
    assert gt.unreachable_rooms() == []
    # Straight through the opening: 1 m from the living room's middle to the toilet's success region.
    assert gt.distance_to_success(2.0, 3.6, "Toilet") < 4.0


@pytest.mark.parametrize("empty, expected_m", [(False, 1.0), (True, 4.0)])
def test_an_empty_wall_renders_nothing(sim, empty, expected_m):
    reset_inline(sim, open_plan(empty), 3.0, 2.0)
    frame = sim.render(3.0, 2.0, 90.0)  # facing +x: the shared segment at x = 4, the far wall at x = 7
    h, w = frame.depth_m.shape
    assert float(np.median(frame.depth_m[h // 2, w // 2 - 5:w // 2 + 5])) == pytest.approx(expected_m, abs=0.05)


@pytest.mark.parametrize("name", OPEN_PLAN_HOUSES)
def test_real_open_plan_houses_have_every_room_reachable(name):
    gt = GroundTruth(parse_house(read_house_json(HOUSES / name), name), SimulatorConfig())
    assert gt.unreachable_rooms() == []
