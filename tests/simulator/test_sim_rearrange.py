"""Objects moved between queries (`lgr_simulator.rearrange`): plausible places from the house's
own layout, passages kept, the same rng the same layout."""

from __future__ import annotations

import json
import math

import numpy as np

from lgr_simulator.config import SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house
from lgr_simulator.rearrange import rearrange

from tests.conftest import HOUSES

HOUSE = json.loads((HOUSES / "procthor_4room_mq1.json").read_text())


def test_nothing_moves_at_p_zero_and_the_input_is_not_changed():
    before = json.dumps(HOUSE, sort_keys=True)
    layout, moved = rearrange(HOUSE, "mq1", 0.0, np.random.default_rng(0))
    assert moved == [] and json.dumps(layout, sort_keys=True) == before == json.dumps(HOUSE, sort_keys=True)


def test_moves_are_plausible_and_keep_the_house_navigable():
    config = SimulatorConfig()
    original = parse_house(HOUSE, "mq1")
    layout, moved = rearrange(HOUSE, "mq1", 1.0, np.random.default_rng(3), config)
    house = parse_house(layout, "mq1-moved")
    assert len(house.objects) == len(original.objects) and moved
    rooms = {r.id: r.room_type for r in original.rooms}
    types_in = {}
    for o in original.objects:
        if o.parent == 0 and o.bottom_m <= 0.05:
            types_in.setdefault(o.object_type, set()).add(rooms.get(o.room_id))
    after = {o.object_id: o for o in house.objects}
    before = {o.object_id: o for o in original.objects}
    for m in moved:
        o = after[m.object_id]
        assert math.dist((o.position[0], o.position[2]), (m.after[0], m.after[2])) < 1e-6
        if m.onto is None:  # a floor object: to a room of a type it stands in, height unchanged
            assert rooms[o.room_id] in types_in[o.object_type] and o.position[1] == before[m.object_id].position[1]
        else:  # onto a receptacle's top
            assert after[m.onto].instance_id == o.parent
            assert abs(o.bottom_m - after[m.onto].top_m) < 1e-6
    # Walls, doors, built-ins and wall objects stay; every room stays reachable.
    for o in original.objects:
        if o.object_type in ("Sink", "Fridge") or (o.parent == 0 and o.bottom_m > 0.05):
            assert after[o.object_id].position == o.position
    truth = GroundTruth(house, config)
    assert truth.unreachable_rooms() == GroundTruth(original, config).unreachable_rooms()
    again, _ = rearrange(HOUSE, "mq1", 1.0, np.random.default_rng(3), config)
    assert again == layout
