"""The room-knowledge ceiling (`lgr_eval/bounds/room_ceiling.py`, issue 32 §2) on a small hand-made
house: frontiers labelled with the room they open onto, views with the rooms of the frontiers in
their sector, searched rooms without the target at zero, the prior from tuning houses only."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lgr_common.geometry import GridFrame
from lgr_common.messages import CellState
from lgr_common.messages.ranking import RankCandidate, RankRequest
from lgr_simulator import planar

from lgr_eval.bounds import rankers as bounds
from lgr_eval.bounds import room_ceiling as ceiling
from lgr_eval.bounds.variants import Variant, parse_variant
from lgr_eval.episodes.sets import SETS, TUNING_SETS

from tests.eval.results.test_eval_strata import fast_env  # noqa: F401  (the fixture)
from tests.simulator.test_sim_strata import house

# The house of test_sim_strata: bedroom A (x 0-4), living room H (x 4-8), bathroom B (x 8-11),
# all z 0-4, kitchen C above H (z 4-7); doors A|H at x=4, H|B at x=8 (z 1.5-2.5), H|C at z=4
# (x 5.5-6.5). A bed in A, a toilet in B, a sofa in H.
RES = 0.05
FRAME = GridFrame(-0.5, -0.5, RES, 160, 240)  # x -0.5..11.5, z -0.5..7.5
ROW_Z, COL_X = FRAME.to_world(np.arange(FRAME.rows), np.zeros(FRAME.rows))[1], \
    FRAME.to_world(np.zeros(FRAME.cols), np.arange(FRAME.cols))[0]


def cells_where(x0: float, x1: float, z0: float, z1: float) -> np.ndarray:
    rows = np.flatnonzero((ROW_Z > z0) & (ROW_Z < z1))
    cols = np.flatnonzero((COL_X > x0) & (COL_X < x1))
    return np.array([(r, c) for r in rows for c in cols], dtype=np.int64)


def states(known_bedroom: bool = False) -> np.ndarray:
    """H known (free), with an unknown patch behind the sofa round (6, 1); A known too if asked."""
    grid = np.full((FRAME.rows, FRAME.cols), CellState.UNKNOWN, dtype=np.uint8)
    for r, c in cells_where(4.0, 8.0, 0.0, 4.0):
        grid[r, c] = CellState.FREE
    for r, c in cells_where(5.7, 6.3, 0.7, 1.3):
        grid[r, c] = CellState.UNKNOWN
    if known_bedroom:
        for r, c in cells_where(0.0, 4.0, 0.0, 4.0):
            grid[r, c] = CellState.FREE
    return grid


# Frontier cells: the free cells of H at each door, and round the patch behind the sofa.
FRONTIERS = {
    "f1": ("room|3", cells_where(7.95, 8.0, 1.5, 2.5), (7.97, 2.0)),   # H -> B
    "f2": ("room|4", cells_where(5.5, 6.5, 3.95, 4.0), (6.0, 3.97)),   # H -> C
    "f3": ("room|1", cells_where(4.0, 4.05, 1.5, 2.5), (4.03, 2.0)),   # H -> A
    "f4": ("room|2", cells_where(5.65, 6.35, 1.3, 1.35), (6.0, 1.32)),  # H, behind the sofa
}


@pytest.fixture(scope="module")
def truth():
    return house()


@pytest.fixture(scope="module")
def label(truth):
    return ceiling.room_labeller([(r.id, r.polygon) for r in truth.house.rooms], planar.points_in_polygon)


def frontier_rooms(label, grid) -> list[ceiling.FrontierRooms]:
    return [ceiling.FrontierRooms(fid, xz, len(cells), ceiling.leads_into(cells, grid, FRAME, label))
            for fid, (_, cells, xz) in FRONTIERS.items()]


def test_a_frontier_is_labelled_with_the_room_it_opens_onto(label):
    grid = states()
    for fid, (room, cells, _) in FRONTIERS.items():
        assert set(ceiling.leads_into(cells, grid, FRAME, label)) == {room}, fid
    # A frontier in the middle of known floor opens onto nothing.
    assert ceiling.leads_into(cells_where(6.9, 7.1, 2.9, 3.1), grid, FRAME, label) == {}


def test_a_few_stray_cells_of_another_room_do_not_count(label):
    # Cells of H at the wall to B outside the door: the 3-cell neighbourhood holds unknown cells
    # of B only past x=8; mixed with many unknown cells of H, B's share stays below MIN_SHARE.
    grid = states()
    for r, c in cells_where(7.2, 8.0, 0.2, 1.0):
        grid[r, c] = CellState.UNKNOWN
    cells = np.concatenate([cells_where(7.15, 7.2, 0.2, 1.0), cells_where(7.2, 7.95, 1.0, 1.05)])
    assert set(ceiling.leads_into(cells, grid, FRAME, label)) == {"room|2"}


def test_views_lead_into_the_rooms_of_the_frontiers_in_their_sector(label):
    request = RankRequest(target="toilet", candidates=[
        RankCandidate(id=f"v{i}", heading_deg=h, objects=[], frontier_cells=0) for i, h in enumerate((0, 90, 180, 270))])
    rooms_of = ceiling.candidate_rooms(request, (6.0, 2.0), frontier_rooms(label, states()), 45.0)
    assert rooms_of == {"v0": {"room|4"}, "v1": {"room|3"}, "v2": {"room|2"}, "v3": {"room|1"}}


def test_the_ceiling_goes_for_the_room_type_that_holds_the_target(truth, label):
    prior = ceiling.room_prior([truth.house])  # here: toilets in bathrooms, beds in bedrooms
    assert prior.p("Toilet", "Bathroom") == 1.0 and prior.p("Toilet", "Kitchen") == 0.0
    request = RankRequest(target="toilet", candidates=[
        RankCandidate(id=f"v{i}", heading_deg=h, objects=[], frontier_cells=c)
        for i, (h, c) in enumerate(((0, 30), (90, 20), (180, 10), (270, 5)))])
    rooms_of = ceiling.candidate_rooms(request, (6.0, 2.0), frontier_rooms(label, states()), 45.0)
    room_types = {r.id: r.room_type for r in truth.house.rooms}

    def order(target_type: str, grid: np.ndarray) -> list[str]:
        floors = ceiling.room_floors(truth.reachable(), truth.frame, label)
        searched = ceiling.searched(floors, grid, FRAME)
        holding = {i.room_id for i in truth.instances_of(target_type)}
        values = ceiling.room_values(prior, target_type, room_types, searched, holding)
        return [request.candidates[i].id for i in ceiling.ceiling_order(request, rooms_of, values)]

    assert order("Toilet", states()) == ["v1", "v0", "v2", "v3"]  # B first, then by frontier cells
    assert order("Bed", states()) == ["v3", "v0", "v1", "v2"]
    # Its knowledge: the candidates' values, normalised (all of it on the bathroom's view here).
    floors = ceiling.room_floors(truth.reachable(), truth.frame, label)
    values = ceiling.room_values(prior, "Toilet", room_types, ceiling.searched(floors, states(), FRAME),
                                 {i.room_id for i in truth.instances_of("Toilet")})
    knowledge = bounds.proportional(ceiling.candidate_values(request, rooms_of, values))
    assert knowledge == pytest.approx([0.0, 1.0, 0.0, 0.0])
    assert bounds.proportional([0.0, 0.0]) == [0.5, 0.5]


def test_a_searched_room_without_the_target_is_worth_nothing(truth, label):
    floors = ceiling.room_floors(truth.reachable(), truth.frame, label)
    assert set(floors) == {"room|1", "room|2", "room|3", "room|4"}
    assert ceiling.searched(floors, states(), FRAME) == {"room|2"}
    assert ceiling.searched(floors, states(known_bedroom=True), FRAME) == {"room|1", "room|2"}
    prior = ceiling.room_prior([truth.house])
    room_types = {r.id: r.room_type for r in truth.house.rooms}
    searched = {"room|1", "room|2"}
    beds = {i.room_id for i in truth.instances_of("Bed")}
    sofas = {i.room_id for i in truth.instances_of("Sofa")}
    # The bedroom was searched and holds the bed: its prior stands; the living room holds the sofa.
    assert ceiling.room_values(prior, "Bed", room_types, searched, beds)["room|1"] == 1.0
    assert ceiling.room_values(prior, "Sofa", room_types, searched, sofas)["room|2"] == 1.0
    # Searched without a sofa: zero, whatever the prior says.
    biased = ceiling.RoomPrior({"Bedroom": {"Sofa": 0.5}}, {"Bedroom": 1}, {}, ("x",))
    assert ceiling.room_values(biased, "Sofa", room_types, searched, sofas)["room|1"] == 0.0
    assert ceiling.room_values(biased, "Sofa", room_types, set(), sofas)["room|1"] == 0.5
    # room-searched: the same negative evidence, every other room alike (no knowledge of types).
    flat = ceiling.room_values(None, "Sofa", room_types, searched, sofas)
    assert flat == {"room|1": 0.0, "room|2": 1.0, "room|3": 1.0, "room|4": 1.0}


def test_the_prior_is_counted_on_tuning_houses_only():
    prior = ceiling.tuning_prior()
    tuning = set().union(*(SETS[name].ids() for name in TUNING_SETS))
    others = set().union(*(s.ids() for name, s in SETS.items() if name not in TUNING_SETS))
    assert set(prior.houses) == tuning and not set(prior.houses) & others
    assert prior.p("Toilet", "Bathroom") > 0.9 and prior.p("Bed", "Bedroom") > 0.9
    assert prior.p("Toilet", "Kitchen") < 0.1
    # A room type no tuning house has (a hallway) takes the rate over all rooms.
    assert prior.p("Chair", "Hallway") == prior.overall["Chair"]
    json.dumps(prior.holds)  # plain numbers: it can be written into a report


def test_room_ceiling_is_a_ranker_and_room_oracle_an_old_name_of_room_in_view():
    assert parse_variant("lgr-fused@room-searched") == Variant("lgr-fused", "room-searched")
    assert parse_variant("lgr-fused@room-ceiling") == Variant("lgr-fused", "room-ceiling")
    assert parse_variant("lgr-fused@room-oracle") == Variant("lgr-fused", "room-in-view")
    assert parse_variant("lgr@room-oracle+perfect").name == "lgr@room-in-view+perfect"


def test_a_policy_runs_on_the_ceiling_in_process(tmp_path, fast_env):
    from lgr_eval.commands.eval import main
    from tests.conftest import HOUSES

    out = tmp_path / "run"
    assert main(["--house", str(HOUSES / "procthor_kitchen_living_mq8.json"), "--episodes", "2", "--seed", "4",
                 "--policies", "random,lgr-fused@room-ceiling",
                 "--max-viewpoints", "3", "--pictures", "0", "--out", str(out)]) == 0
    episodes = json.loads((out / "results.json").read_text())["episodes"]
    assert {e["policy"] for e in episodes} == {"random", "lgr-fused@room-ceiling"}
    ceiling_runs = [e for e in episodes if e["policy"] == "lgr-fused@room-ceiling"]
    assert all(e["error"] is None and e["ranker_calls"] > 0 for e in ceiling_runs)
