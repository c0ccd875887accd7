"""Issue 32's protocol additions: the branching house sets (pairwise disjoint), `--targets` and
`--min-geodesic`, and episodes that carry their stratum without changing what they are."""

from __future__ import annotations

import asyncio
import json

import pytest
from pydantic import BaseModel, ConfigDict

from lgr_common.messages import EpisodeSpec, EpisodesQuery, HouseRef, RobotPose

from lgr_eval.backends.inprocess import sample_inprocess
from lgr_eval.commands.eval import parse_args, plan
from lgr_eval.episodes import sets
from lgr_eval.episodes.plan import episodes_query, house_ref
from lgr_eval.episodes.sets import HOUSES_DIR, SETS, HouseSet, house_files, overlap

from tests.conftest import HOUSES

HOUSE = HOUSES / "procthor_4room_mq1.json"


# -- the branching sets --------------------------------------------------------------------------
def test_branching_sets_resolve_their_committed_files():
    tuning = house_files("tuning-branching", HOUSES_DIR / "unused-cache")
    report = house_files("report-branching", HOUSES_DIR / "unused-cache")
    assert [p.stem for p in tuning] == [f"branching_s{s}" for s in range(1000, 1008)]
    assert [p.stem for p in report] == [f"branching_s{s}" for s in range(2000, 2010)]
    assert all(p.parent == HOUSES_DIR / "branching" / "report" for p in report)
    assert len(report) >= 8  # the "at least 8 report houses"
    assert sorted(p.name for p in (HOUSES_DIR / "branching" / "report").glob("*.json")) == sorted(p.name for p in report)


def test_every_pair_of_sets_is_disjoint():
    assert overlap() == set()
    names = list(SETS)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not SETS[a].ids() & SETS[b].ids(), (a, b)


def test_overlap_finds_a_house_shared_by_two_sets_of_several(monkeypatch):
    # Shared by two of three sets only: the intersection of all three is empty, overlap() is not.
    monkeypatch.setattr(sets, "SETS", {
        "a": HouseSet("a", real=("x",), generated=(1,)),
        "b": HouseSet("b", real=("y",), committed=("branching/tuning/x",)),
        "c": HouseSet("c", real=("z",)),
    })
    assert sets.overlap() == {"x"}


def test_eval_cli_selects_a_branching_set(tmp_path):
    args = parse_args(["--set", "report-branching", "--out", str(tmp_path / "out"), "--policies", "random"])
    assert [h.stem for h in args.house] == [f"branching_s{s}" for s in range(2000, 2010)]


# -- --targets and --min-geodesic ----------------------------------------------------------------
def _args(tmp_path, *extra):
    return parse_args(["--house", str(HOUSE), "--out", str(tmp_path / "out"), "--policies", "random", *extra])


def test_defaults_leave_the_plan_as_today(tmp_path):
    made = plan(_args(tmp_path))
    assert made.targets is None and made.min_geodesic_m == 3.0


def test_targets_take_types_or_labels_each_once(tmp_path):
    made = plan(_args(tmp_path, "--targets", "bed, Toilet,toilet,house plant", "--min-geodesic", "4.5"))
    assert made.targets == ("Bed", "Toilet", "HousePlant") and made.min_geodesic_m == 4.5


@pytest.mark.parametrize("bad", [["--targets", "unicorn"], ["--targets", ","], ["--min-geodesic", "-1"],
                                 ["--targets", "bed", "--sequence", "2"]])
def test_bad_episode_choices_are_refused(tmp_path, bad, capsys):
    with pytest.raises(SystemExit):
        _args(tmp_path, *bad)
    err = capsys.readouterr().err
    assert "--targets" in err or "--min-geodesic" in err


def test_targets_and_min_geodesic_reach_the_sampler():
    ref = house_ref(HOUSE, inline=False)
    episodes = asyncio.run(sample_inprocess([ref], 12, 0, ("Toilet", "Bed"), 5.0))[ref.house_id][1]
    assert {e.target_type for e in episodes} <= {"Toilet", "Bed"} and len({e.target_type for e in episodes}) == 2
    assert all(e.shortest_path_m >= 5.0 for e in episodes)


def test_default_episodes_are_todays_byte_for_byte_with_the_stratum_beside_them():
    """The evaluator now asks for strata; the episodes themselves are those of the query without."""
    from lgr_simulator.settings import SimulatorSettings
    from lgr_simulator.simulator import Simulator

    ref = house_ref(HOUSE, inline=False)
    simulator = Simulator("sampler", SimulatorSettings.load().config())
    try:
        plain = simulator.episodes(EpisodesQuery(house=ref, count=8, seed=0)).episodes
    finally:
        simulator.close()
    sampled = asyncio.run(sample_inprocess([ref], 8, 0))[ref.house_id][1]
    assert all(s.stratum in ("start_room", "no_decision", "decision") for s in sampled)
    assert all(s.wrong_branches is not None and (s.wrong_branches > 0) == (s.stratum == "decision")
               for s in sampled if s.stratum != "start_room")
    stripped = [s.model_copy(update={"stratum": None, "wrong_branches": None}) for s in sampled]
    assert [e.model_dump_json() for e in stripped] == [e.model_dump_json() for e in plain]
    assert "stratum" not in plain[0].model_dump_json()


# -- the wire: old readers keep working ----------------------------------------------------------
class _V1EpisodeSpec(BaseModel):
    """EpisodeSpec as it was before issue 32 (strict about unknown fields, as every Model is)."""

    model_config = ConfigDict(extra="forbid")
    house_id: str
    index: int
    episode_id: str
    start: dict
    target: str
    target_type: str
    shortest_path_m: float


class _V1EpisodesQuery(BaseModel):
    model_config = ConfigDict(extra="forbid")
    version: int
    house: dict
    count: int
    seed: int
    targets: list[str] | None = None
    min_geodesic_m: float = 3.0


def _spec(**extra) -> EpisodeSpec:
    return EpisodeSpec(house_id="h", index=0, episode_id="h-s0-e000", start=RobotPose(x=1.0, z=2.0, yaw_deg=3.0),
                       target="toilet", target_type="Toilet", shortest_path_m=4.0, **extra)


def test_an_episode_without_a_stratum_reads_as_the_first_shape():
    _V1EpisodeSpec.model_validate_json(_spec().model_dump_json())
    with_stratum = _spec(stratum="decision", wrong_branches=2)
    assert json.loads(with_stratum.model_dump_json())["stratum"] == "decision"
    assert EpisodeSpec.model_validate_json(with_stratum.model_dump_json()) == with_stratum


def test_a_query_that_asks_for_no_strata_reads_as_the_first_shape():
    query = EpisodesQuery(house=HouseRef(house_id="h", path="/x.json"), count=2, seed=0)
    _V1EpisodesQuery.model_validate_json(query.model_dump_json())
    asked = episodes_query(HouseRef(house_id="h", path="/x.json"), 2, 0)
    assert asked.strata and EpisodesQuery.model_validate_json(asked.model_dump_json()) == asked
    with pytest.raises(ValueError):
        _V1EpisodesQuery.model_validate_json(asked.model_dump_json())  # an old simulator refuses it: documented
