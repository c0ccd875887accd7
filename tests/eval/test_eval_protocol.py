"""The evaluation protocol of issue 13: fixed house sets, Habitat's success rule, paired
differences against random, and the evaluation-only rankers (fast: no episode is run)."""

from __future__ import annotations

import ast
import math
import zlib
from pathlib import Path

import numpy as np
import pytest

from lgr_common.messages import JudgeResult, NavigateResult
from lgr_common.messages.ranking import RankCandidate, RankRequest
from lgr_navigator.measures import EpisodeOutcome, measure_episode
from lgr_perception.config import NOISE_PRESETS

from lgr_eval.bounds import rankers as bounds
from lgr_eval.commands.eval import parse_args
from lgr_eval.results.report import paired, paired_difference, summary_markdown, summarise
from lgr_eval.episodes.tasks import EpisodeRecord
from lgr_eval.episodes.sets import HOUSES_DIR, SETS, generated_id, house_files, overlap
from lgr_eval.bounds.variants import Variant, noises, parse_variant

REPO = Path(__file__).resolve().parents[2]


# -- house sets ---------------------------------------------------------------------------------
def test_sets_are_disjoint_and_big_enough():
    assert overlap() == set()
    tuning, report = SETS["tuning"], SETS["report"]
    assert len(tuning.real) <= 4
    assert len(report.real) >= 6 and len(report.real) + len(report.generated) >= 8
    assert not set(tuning.generated) & set(report.generated)


def test_every_real_house_is_in_exactly_one_set():
    on_disk = {p.stem for p in HOUSES_DIR.glob("*.json")}
    listed = [h for s in SETS.values() for h in s.real]
    assert sorted(listed) == sorted(on_disk)


def test_set_resolves_real_files_and_reuses_the_generated_cache(tmp_path):
    seed = SETS["report"].generated[0]
    cached = tmp_path / f"{generated_id(seed)}.json"
    cached.write_text("{}")  # present: never regenerated
    files = house_files("report", tmp_path)
    assert [f.stem for f in files[:len(SETS["report"].real)]] == list(SETS["report"].real)
    assert cached in files and cached.read_text() == "{}"


def test_eval_cli_selects_a_set(tmp_path):
    for seed in SETS["tuning"].generated:
        (tmp_path / f"{generated_id(seed)}.json").write_text("{}")
    args = parse_args(["--set", "tuning", "--generated-dir", str(tmp_path), "--houses-dir", str(HOUSES_DIR),
                       "--out", str(tmp_path / "out"), "--policies", "random,lgr-fused@oracle,lgr+perfect",
                       "--ranker", "shuffled"])
    assert [h.stem for h in args.house] == [*SETS["tuning"].real, *(generated_id(s) for s in SETS["tuning"].generated)]
    assert args.policy_list == ["random@shuffled", "lgr-fused@oracle", "lgr@shuffled+perfect"]


def test_eval_cli_rejects_bounds_in_services_mode(tmp_path):
    with pytest.raises(SystemExit):
        parse_args(["--house", str(HOUSES_DIR / "procthor_4room_mq1.json"), "--out", str(tmp_path),
                    "--mode", "services", "--policies", "lgr@oracle"])


# -- variants -----------------------------------------------------------------------------------
def test_variant_grammar():
    assert parse_variant("lgr-fused") == Variant("lgr-fused")
    assert parse_variant("lgr@oracle+perfect") == Variant("lgr", "oracle", "perfect")
    assert parse_variant("random+default").name == "random+default"
    for bad in ("lgr@", "lgr+", "lgr@telepathy", "lgr+blurry", "@oracle"):
        with pytest.raises(ValueError):
            parse_variant(bad)
    with pytest.raises(ValueError, match="unknown policy"):
        parse_variant("teleport", {"lgr", "random"})


def test_variant_noises_are_the_perception_presets():
    assert set(noises()) == set(NOISE_PRESETS) and "learned" in noises()
    assert parse_variant("lgr-fused+learned") == Variant("lgr-fused", "service", "learned")
    with pytest.raises(ValueError, match="choose from"):
        parse_variant("lgr-fused+blurry")


# -- success rule -------------------------------------------------------------------------------
def _outcome(stop: str, near: bool) -> EpisodeOutcome:
    navigate = NavigateResult(episode_id="e", policy="random", stop_reason=stop, viewpoints=3)
    judge = JudgeResult(episode_id="e", success=near, distance_to_success_m=0.0 if near else 2.0,
                        path_length_m=8.0, shortest_path_m=4.0)
    return EpisodeOutcome(navigate, judge, 1.0)


@pytest.mark.parametrize("stop", ["budget_viewpoints", "budget_distance", "no_frontier", "stuck", "error"])
def test_an_episode_that_does_not_stop_by_itself_fails_even_at_the_target(stop):
    values = measure_episode(_outcome(stop, near=True))
    assert values["success"] == 0.0 and values["spl"] == 0.0


def test_success_needs_the_stop_and_the_ground_truth():
    assert measure_episode(_outcome("target_reached", near=True))["spl"] == pytest.approx(0.5)
    assert measure_episode(_outcome("target_reached", near=False))["success"] == 0.0


# -- paired differences -------------------------------------------------------------------------
def _record(house: str, episode: str, policy: str, spl: float) -> EpisodeRecord:
    return EpisodeRecord(house=house, episode=episode, policy=policy, target="toilet", success=spl > 0, spl=spl,
                         path_length_m=1.0, shortest_path_m=1.0, viewpoints=1, ranker_calls=0, wall_s=0.0,
                         soft_spl=spl, distance_to_success_m=0.0, stop_reason="target_reached", target_seen=True,
                         bumps=0)


def test_paired_difference_is_the_mean_difference_with_a_paired_interval():
    pairs = [(0.6, 0.5), (0.7, 0.5), (0.5, 0.5), (0.9, 0.4)]
    out = paired_difference(pairs)
    assert out["diff"] == pytest.approx(0.2) and out["n"] == 4
    assert out["ci95"][0] <= 0.2 <= out["ci95"][1] and out["ci95"][0] >= 0.0  # every difference >= 0
    assert out["relative"] == pytest.approx(2.7 / 1.9 - 1)
    same = paired_difference([(0.3, 0.3)] * 5)
    assert same["diff"] == 0.0 and same["ci95"] == [0.0, 0.0]


def test_pairing_is_by_episode_per_house_and_overall():
    records = [_record("a", "a-e0", "random", 0.2), _record("a", "a-e0", "lgr", 0.6),
               _record("a", "a-e1", "random", 0.4), _record("a", "a-e1", "lgr", 0.4),
               _record("b", "b-e0", "random", 0.0), _record("b", "b-e0", "lgr", 0.3),
               _record("b", "b-e1", "lgr", 0.9)]  # no random for b-e1: not paired
    versus = paired(records)
    assert versus["a"]["lgr"]["diff"] == pytest.approx(0.2)
    assert versus["b"]["lgr"]["n"] == 1 and versus["b"]["lgr"]["diff"] == pytest.approx(0.3)
    assert versus["all"]["lgr"]["n"] == 3 and versus["all"]["lgr"]["diff"] == pytest.approx(0.7 / 3)
    text = summary_markdown(summarise(records), {"command": "x"}, versus)
    assert "SPL − random, paired" in text and "+0.200" in text


# -- evaluation-only rankers --------------------------------------------------------------------
def _views_request() -> RankRequest:
    return RankRequest(target="toilet", request_id="r1",
                       candidates=[RankCandidate(id=f"v{i}", heading_deg=45.0 * i) for i in range(8)])


def test_oracle_ranks_the_sector_of_the_nearest_reachable_instance_first():
    # Robot at the origin; an instance due +x (heading 90) 6 m away by path, one due +z
    # (heading 0) 3 m away, one due -x (heading 270) unreachable.
    targets = [bounds.Target((5.0, 0.0), lambda x, z: 6.0), bounds.Target((0.0, 2.0), lambda x, z: 3.0),
               bounds.Target((-4.0, 0.0), lambda x, z: math.inf)]
    order = bounds.oracle_order(_views_request(), (0.0, 0.0), targets, 45.0, lambda cid: math.inf)
    ids = [f"v{i}" for i in order]
    assert ids[:2] == ["v0", "v2"]
    # The rest by the angle to the nearest instance's bearing (0): 45 and 315 next, 180 last.
    assert set(ids[2:4]) == {"v1", "v7"} and ids[-1] == "v4"


def test_oracle_ranks_frontier_candidates_by_their_distance_to_the_target():
    request = RankRequest(target="toilet", candidates=[RankCandidate(id=f"f{i}", heading_deg=0.0) for i in range(3)])
    distances = {"f0": 7.0, "f1": math.inf, "f2": 2.0}
    order = bounds.oracle_order(request, (0.0, 0.0), [], 45.0, distances.__getitem__)
    assert order == [2, 0, 1]


def test_shuffled_is_a_seeded_permutation():
    request = _views_request()
    one = bounds.shuffled_order(request, 0, "ep-lgr", 3)
    assert sorted(one) == list(range(8))
    assert one == bounds.shuffled_order(request, 0, "ep-lgr", 3)
    assert one != bounds.shuffled_order(request, 0, "ep-lgr", 4) or one != bounds.shuffled_order(request, 1, "ep", 3)
    response = bounds.respond(request, one, "shuffled")
    assert response.ranking == [f"v{i}" for i in one] and response.scores[response.ranking[0]] == 1.0
    # A ranking's knowledge by default: its reciprocal ranks, normalised; a bound without any: uniform.
    assert response.knowledge[response.ranking[0]] == pytest.approx(1.0 / sum(1.0 / r for r in range(1, 9)))
    flat = bounds.respond(request, bounds.frontier_order(request), "frontier", bounds.uniform(request))
    assert set(flat.knowledge.values()) == {1.0 / 8}


def test_no_service_package_can_import_the_evaluation():
    """The bounds read ground truth: no service may reach lgr_eval (where they live), nor the
    launcher lgr_cli; no lib may import a service or the evaluation."""
    offenders = []
    forbidden = {"services": {"lgr_eval", "lgr_cli"}, "libs": {"lgr_eval", "lgr_simulator", "lgr_perception",
                                                                 "lgr_mapper", "lgr_ranker", "lgr_navigator"}}
    for layer, names_forbidden in forbidden.items():
        for path in (REPO / layer).rglob("*.py"):
            tree = ast.parse(path.read_text(), str(path))
            for node in ast.walk(tree):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
                offenders += [f"{path.relative_to(REPO)}: {n}" for n in names if n.split(".")[0] in names_forbidden]
    for path in (REPO / "services").rglob("*.py"):
        offenders += [f"{path.relative_to(REPO)} names {n}" for n in ("lgr_eval", "lgr_cli") if n in path.read_text()]
    for pyproject in (REPO / "services").glob("*/pyproject.toml"):
        if "lgr-cli" in pyproject.read_text() or "lgr-eval" in pyproject.read_text():
            offenders.append(f"{pyproject.relative_to(REPO)} depends on lgr-cli or lgr-eval")
    assert not offenders, offenders


def test_the_paper_profile_names_real_settings_of_the_cores():
    import dataclasses

    from lgr_mapper.config import MapperConfig
    from lgr_navigator.config import NavigatorConfig

    from lgr_eval.bounds.variants import PROFILES

    paper = PROFILES["paper"]
    mapper = dataclasses.replace(MapperConfig(), **paper["mapper"])
    navigator = dataclasses.replace(NavigatorConfig(), **paper["navigator"])
    assert mapper.score_fusion == "sum" and navigator.max_segment_m is None and navigator.fused_score_floor == 0.0
    assert PROFILES["default"] == {}


def test_view_room_is_the_room_holding_most_depth_hits():
    from lgr_simulator import planar

    square = lambda x0, x1: np.array([[x0, 0.0], [x1, 0.0], [x1, 4.0], [x0, 4.0]])
    rooms = [("Kitchen", square(0.0, 4.0)), ("Bathroom", square(4.0, 6.0)), ("Garage", square(6.0, 9.0))]
    # Hits on the wall x = 4 (pulled back into the kitchen) and two deep in the bathroom.
    hits = np.array([[4.0, 1.0], [4.0, 2.0], [4.0, 3.0], [5.0, 2.0], [5.5, 2.0]])
    assert bounds.view_room(hits, (1.0, 2.0), rooms, planar.points_in_polygon) == "kitchen"
    assert bounds.view_room(hits[3:], (1.0, 2.0), rooms, planar.points_in_polygon) == "bathroom"
    assert bounds.view_room(np.array([[7.0, 2.0]]), (1.0, 2.0), rooms, planar.points_in_polygon) is None
    assert bounds.view_room(np.zeros((0, 2)), (1.0, 2.0), rooms, planar.points_in_polygon) is None


def test_room_oracle_replaces_only_the_backends_room_classification():
    from lgr_ranker.backends.embedding import EmbeddingBackend, RoomTexts
    from lgr_ranker.query import normalise

    def encode(text: str) -> np.ndarray:  # a fixed random vector per text: no model needed
        return np.random.default_rng(zlib.crc32(text.encode())).normal(size=16)

    request = RankRequest(target="toilet", candidates=[
        RankCandidate(id="v0", objects=["sofa"], heading_deg=0.0), RankCandidate(id="v1", heading_deg=45.0),
        RankCandidate(id="v2", objects=["bed"], heading_deg=90.0)])
    query = normalise(request, "paper")
    real = EmbeddingBackend(lambda: encode, RoomTexts.load())
    oracle = bounds.room_oracle_backend(EmbeddingBackend)(lambda: encode, RoomTexts.load())
    assert oracle.rank_sync(query) == real.rank_sync(query)  # nothing given: the real ranker
    oracle.given = {"v0": "bathroom", "v1": "kitchen"}
    told = oracle.rank_sync(query)
    assert told.rooms[:2] == ("bathroom", "kitchen") and told.rooms[2] == real.rank_sync(query).rooms[2]


def test_the_record_has_one_field_per_registered_measure_and_a_failed_one_is_measured_too():
    from dataclasses import fields

    from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask
    from lgr_common.messages import EpisodeSpec, HouseRef, RobotPose
    from lgr_navigator.measures import MEASURES

    names = [f.name for f in fields(EpisodeRecord)]
    assert names[:4] == ["house", "episode", "policy", "target"]
    assert names[4:4 + len(MEASURES)] == list(MEASURES)
    spec = EpisodeSpec(episode_id="h-e0", house_id="h", index=0, target="toilet", target_type="Toilet",
                       start=RobotPose(x=0.0, z=0.0), shortest_path_m=3.5)
    failed = EpisodeRecord.failed(EpisodeTask(spec, HouseRef(house_id="h", path="h.json"), "random", 0), "boom")
    assert (failed.success, failed.spl, failed.soft_spl, failed.stop_reason, failed.error) == (
        False, 0.0, 0.0, "error", "boom")
    assert failed.shortest_path_m == failed.distance_to_success_m == 3.5 and failed.viewpoints == 0
    assert EpisodeRecord(**failed.to_json()) == failed
