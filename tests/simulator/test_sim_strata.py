"""Episode strata on hand-made houses: target in the start room, no room-level decision, decision."""

from __future__ import annotations

import pytest
from lgr_simulator import SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house
from lgr_simulator.strata import STRATA, Stratum, classify, classify_episode, summarize, target_group
from lgr_simulator.writer import HouseWriter

from tests.simulator.houses import obj

# A bedroom (A), a living room (H), a bathroom (B) in a row, and a kitchen (C) above H:
#
#            +--------+
#            |   C    |  z 4..7
#   +-------+----D----+-------+
#   |   A   D   H     D   B   |  z 0..4
#   +-------+---------+-------+
#   x 0     4         8       11
BED = obj("1|1", "Bed_1", 1.5, 0.455, 1.2)
TOILET = obj("3|1", "Toilet_2", 10.6, 0.47, 3.5, 180)
SOFA = obj("2|1", "RoboTHOR_sofa_alrid", 6.0, 0.41, 0.6)


def house(kitchen: str = "door", blocked: bool = False, objects=(BED, TOILET, SOFA)) -> GroundTruth:
    """kitchen: "door" (a door from H), "open" (H and C open to each other, no wall), "none"
    (no kitchen); blocked: a dresser stands across the kitchen's door."""
    writer = HouseWriter()
    writer.add_room("room|1", "Bedroom", [(0, 0), (0, 4), (4, 4), (4, 0)])
    writer.add_room("room|2", "LivingRoom", [(4, 0), (4, 4), (8, 4), (8, 0)])
    writer.add_room("room|3", "Bathroom", [(8, 0), (8, 4), (11, 4), (11, 0)])
    writer.add_door("door|1|2", "Doorway_10", "room|1", "room|2", (4, 1.5), (4, 2.5))
    writer.add_door("door|2|3", "Doorway_10", "room|2", "room|3", (8, 1.5), (8, 2.5))
    if kitchen != "none":
        writer.add_room("room|4", "Kitchen", [(4, 4), (4, 7), (8, 7), (8, 4)])
    if kitchen == "door":
        writer.add_door("door|2|4", "Doorway_10", "room|2", "room|4", (5.5, 4), (6.5, 4))
    for o in objects:
        writer.add_object(o)
    if blocked:
        writer.add_object(obj("2|9", "Dresser_209_1", 6.0, 0.35, 3.7))  # 2.29 m wide, across the door
    data = writer.house()
    if kitchen == "open":
        for wall in data["walls"]:
            points = wall["polygon"]
            if "exterior" not in wall["id"] and all(abs(p["z"] - 4.0) < 1e-6 for p in points) \
                    and all(4.0 - 1e-6 <= p["x"] <= 8.0 + 1e-6 for p in points):
                wall["empty"] = True
    return GroundTruth(parse_house(data, "strata-test"), SimulatorConfig())


def test_the_room_graph_joins_rooms_through_doors_and_openings_the_robot_fits_through():
    assert house().room_graph() == {"room|1": {"room|2"}, "room|2": {"room|1", "room|3", "room|4"},
                                    "room|3": {"room|2"}, "room|4": {"room|2"}}
    assert house(kitchen="open").room_graph()["room|4"] == {"room|2"}
    assert house(blocked=True).room_graph()["room|4"] == frozenset()


def test_a_target_in_the_start_room_is_the_start_room_stratum():
    s = classify(house(), 3.5, 3.5, "bed")  # the bed stands in A too
    assert s.stratum == "start_room" and s.start_room == "room|1"


def test_a_hub_with_a_door_off_the_path_is_a_decision():
    s = classify(house(), 1.0, 3.5, "Toilet")  # A -> H -> B; H also opens onto C
    assert s == Stratum("decision", 1, "room|1", ("room|1", "room|2", "room|3"))


def test_an_open_connection_is_a_branch_like_a_door():
    assert classify(house(kitchen="open"), 1.0, 3.5, "Toilet").stratum == "decision"


def test_a_forced_way_is_no_decision():
    # Without the kitchen, or with its door blocked, every room on the way has only the way's doors.
    for truth in (house(kitchen="none"), house(blocked=True)):
        s = classify(truth, 1.0, 3.5, "Toilet")
        assert (s.stratum, s.wrong_branches, s.path_rooms) == ("no_decision", 0, ("room|1", "room|2", "room|3"))


def test_the_start_room_counts_and_the_target_room_does_not():
    # From H to the toilet: H's other doors (A and C) are wrong branches.
    assert classify(house(), 6.0, 2.5, "Toilet").wrong_branches == 2
    # From A to the sofa in H: the way ends in H, whose doors are not choices on the way.
    s = classify(house(), 1.0, 3.5, "sofa")
    assert (s.stratum, s.wrong_branches, s.path_rooms) == ("no_decision", 0, ("room|1", "room|2"))


def test_a_type_the_house_lacks_is_an_error():
    with pytest.raises(ValueError, match="Television"):
        classify(house(), 1.0, 3.5, "Television")


def test_episodes_are_classified_and_summarised():
    truth = house()
    strata = [classify_episode(truth, e) for e in truth.episodes("strata-test", 12, seed=0)]
    assert {s.stratum for s in strata} <= set(STRATA)
    summary = summarize(strata)
    assert summary["episodes"] == 12
    assert sum(summary[name] for name in STRATA) == pytest.approx(1.0)
    assert summary["wrong_branches"] == pytest.approx(sum(s.wrong_branches for s in strata) / 12)
    assert summarize([])["decision"] == 0.0


def test_targets_are_grouped_by_what_knowledge_of_rooms_tells():
    assert [target_group(t) for t in ("bed", "Toilet", "sofa", "television", "Chair", "house plant", "Apple")] == [
        "room_specific", "room_specific", "room_specific", "exploration", "exploration", "exploration", "other"]
