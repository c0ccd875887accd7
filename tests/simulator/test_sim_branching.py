"""The `branching` layout (issue 32): 6 to 12 rooms round a hub, en-suite and shared bathrooms,
every room and every target reachable; same seed, same bytes; the default layout unchanged."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from lgr_simulator.cli import house_main, house_problems
from lgr_simulator.generator import generate, generate_house, priors
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house

from tests.conftest import HOUSES

BRANCHING = HOUSES / "branching"
DEFAULT_SHA256 = {
    # generate_house(seed) of the default layout before the branching layout was added.
    0: "875737bafb9de4b5b1c505c0860f077c48b619ab2a1c92b0f9c51d98e94f0dc2",
    11: "24a473299afec943566cc3ecf6e93d0eb387629dff205459d70418e94ebd0459",
}


def check(data: dict, house_id: str) -> GroundTruth:
    """The invariants of a branching house; returns its ground truth."""
    problems, truth = house_problems(data, house_id)
    assert problems == []
    house = truth.house
    types = [r.room_type for r in house.rooms]
    assert 6 <= len(types) <= 12
    assert types.count("Bedroom") >= 2 and types.count("Bathroom") >= 2
    graph = truth.room_graph()
    hub = data["metadata"]["hub"]
    assert house.room(hub).room_type in ("Hallway", "LivingRoom")
    assert len(graph[hub]) >= 3, "the hub opens onto at least three rooms"
    en_suites = data["metadata"]["enSuites"]
    assert en_suites, "at least one en-suite"
    for bath, bed in en_suites.items():
        assert (house.room(bath).room_type, house.room(bed).room_type) == ("Bathroom", "Bedroom")
        assert graph[bath] == {bed}, "an en-suite opens onto its bedroom only"
    shared = [r.id for r in house.rooms if r.room_type == "Bathroom" and r.id not in en_suites]
    assert shared and all(hub in graph[b] for b in shared), "a shared bathroom opens onto the hub"
    assert truth.unreachable_rooms() == [] and truth.unreachable_instances() == []
    assert truth.target_types()
    start = data["metadata"]["agent"]["position"]
    assert truth.plan.is_free(start["x"], start["z"])
    return truth


@pytest.mark.parametrize("seed", [0, 1, 12])  # 12 has a hallway for its hub
def test_branching_houses_keep_their_invariants(seed):
    check(generate(seed, "branching"), f"b{seed}")


def test_a_hallway_hub_holds_what_real_corridors_hold():
    data = generate(12, "branching")
    hub = data["metadata"]["hub"]
    assert next(r for r in data["rooms"] if r["id"] == hub)["roomType"] == "Hallway"
    house = parse_house(data, "b12")
    standing = {o.object_type for o in house.objects if o.room_id == hub and o.parent == 0}
    p = priors()
    assert standing <= set(p.floor_types["Hallway"]) | set(p.wall_types["Hallway"])
    # iGibson's corridors: shelves in 2 of 5, three each on average.
    assert p.presence[("Hallway", "ShelvingUnit")] == (0.4, 3.0, 5)
    assert "Bed" not in p.floor_types["Hallway"] and "Toilet" not in p.floor_types["Hallway"]


def test_the_same_seed_gives_the_same_branching_house_byte_for_byte():
    assert generate_house(7, "branching") == generate_house(7, "branching")
    assert generate_house(7, "branching") != generate_house(8, "branching")
    assert json.loads(generate_house(7, "branching"))["metadata"]["layout"] == "branching"


def test_the_default_layout_is_unchanged():
    for seed, digest in DEFAULT_SHA256.items():
        assert hashlib.sha256(generate_house(seed).encode()).hexdigest() == digest
    assert generate_house(0) == generate_house(0, "default")


def test_an_unknown_layout_is_refused():
    with pytest.raises(ValueError, match="branching"):
        generate(0, "spiral")


def test_the_cli_writes_the_generator_s_bytes(tmp_path: Path):
    out = tmp_path / "h.json"
    assert house_main(["generate", "--layout", "branching", "--seed", "2000", "--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == (BRANCHING / "report" / "branching_s2000.json").read_text(encoding="utf-8")


def test_the_committed_sets_are_disjoint_and_named_by_their_seeds():
    tuning = sorted(p.name for p in (BRANCHING / "tuning").glob("*.json"))
    report = sorted(p.name for p in (BRANCHING / "report").glob("*.json"))
    assert tuning == [f"branching_s{s}.json" for s in range(1000, 1008)]
    assert report == [f"branching_s{s}.json" for s in range(2000, 2010)]
    assert not set(tuning) & set(report)


@pytest.mark.slow
def test_every_committed_branching_house_regenerates_byte_for_byte_and_keeps_the_invariants():
    for path in sorted(BRANCHING.glob("*/branching_s*.json")):
        seed = int(path.stem.removeprefix("branching_s"))
        text = path.read_text(encoding="utf-8")
        assert generate_house(seed, "branching") == text, path
        check(json.loads(text), path.stem)


@pytest.mark.slow
def test_ten_seeds_give_ten_valid_branching_houses():
    digests = set()
    for seed in range(100, 110):
        truth = check(generate(seed, "branching"), f"b{seed}")
        digests.add(truth.house.digest)
    assert len(digests) == 10
