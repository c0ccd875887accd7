"""SPL per episode stratum and target group (issue 32): the records carry the stratum the
simulator's ground truth gives, and summary.md's section has one row per policy and one column
per cell, each with its n."""

from __future__ import annotations

import json

import pytest

from lgr_simulator import SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house, read_house_json
from lgr_simulator.strata import classify_episode

from lgr_eval.commands.eval import main
from lgr_eval.episodes.tasks import EpisodeRecord
from lgr_eval.results.report import CELL_TITLES, strata, strata_markdown, summary_markdown, summarise, write_results

from tests.conftest import HOUSES, free_port

HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"


def record(house: str, index: int, policy: str, spl: float, target: str, stratum: str | None) -> EpisodeRecord:
    return EpisodeRecord(house=house, episode=f"{house}-e{index}", policy=policy, target=target, success=spl > 0,
                         spl=spl, path_length_m=10.0, shortest_path_m=5.0, viewpoints=6, ranker_calls=8, wall_s=1.0,
                         soft_spl=spl, distance_to_success_m=0.0, stop_reason="target_reached", target_seen=True,
                         bumps=0, stratum=stratum, wrong_branches=None if stratum is None else int(stratum == "decision"))


# Episode i: (target, stratum); random scores 0.2, lgr-fused 0.6 on decisions and 0.4 elsewhere.
EPISODES = [("toilet", "decision"), ("bed", "decision"), ("chair", "no_decision"), ("television", "start_room"),
            ("house plant", "decision"), ("sofa", "no_decision")]
RECORDS = [record("h", i, p, (0.2 if p == "random" else 0.6 if s == "decision" else 0.4), t, s)
           for i, (t, s) in enumerate(EPISODES) for p in ("random", "lgr-fused")]


def test_cells_count_each_episode_in_its_stratum_its_group_and_the_decision_room_cell():
    table = strata(RECORDS, [("lgr-fused − random", "lgr-fused", "random")])
    assert table["cells"] == ["start_room", "no_decision", "decision", "room_specific", "exploration",
                              "decision+room_specific"]
    fused = table["spl"]["lgr-fused"]
    assert {c: fused[c]["n"] for c in table["cells"]} == {"start_room": 1, "no_decision": 2, "decision": 3,
                                                          "room_specific": 3, "exploration": 3,
                                                          "decision+room_specific": 2}
    assert fused["decision"]["spl"] == pytest.approx(0.6) and fused["no_decision"]["spl"] == pytest.approx(0.4)
    # room-specific: toilet (decision 0.6), bed (decision 0.6), sofa (no decision 0.4)
    assert fused["room_specific"]["spl"] == pytest.approx((0.6 + 0.6 + 0.4) / 3)
    paired = table["paired"]["lgr-fused − random"]
    assert paired["decision"]["diff"] == pytest.approx(0.4) and paired["decision"]["n"] == 3
    assert paired["start_room"]["diff"] == pytest.approx(0.2)


def test_the_summary_section_has_a_row_per_policy_and_a_column_per_cell_with_n(tmp_path):
    results = write_results(tmp_path, RECORDS, {"command": "lgr eval …", "seed": 0, "mode": "inprocess"})
    markdown = (tmp_path / "summary.md").read_text()
    assert markdown == summary_markdown(results["summary"], {"command": "lgr eval …", "seed": 0, "mode": "inprocess"},
                                        results["paired_vs_random"], results["near_target"], None, results["strata"])
    lines = markdown.splitlines()
    start = lines.index("## SPL by episode stratum and target group (all houses)")
    section = [line for line in lines[start:] if line.startswith("| ")]
    titles = [CELL_TITLES[c] for c in results["strata"]["cells"]]
    assert section[0] == "| policy | " + " | ".join(titles) + " |"
    assert section[1].startswith("| random | 0.200 [0.20, 0.20] (1) | 0.200 [0.20, 0.20] (2) | 0.200 [0.20, 0.20] (3)")
    assert section[2].startswith("| lgr-fused | 0.400 [0.40, 0.40] (1) |")
    assert section[3] == "| A − B | " + " | ".join(titles) + " |"
    assert section[4].startswith("| lgr-fused − random | +0.200 [+0.200, +0.200] (1) |")
    assert len(section) == 5


def test_records_from_before_strata_give_no_section():
    old = [record("h", i, "random", 0.5, "toilet", None) for i in range(3)]
    assert strata(old) == {} and strata_markdown({}) == []
    assert "stratum" not in summary_markdown(summarise(old), {}, None, None, None, strata(old))


@pytest.fixture
def fast_env(monkeypatch):
    """Small tiny-renderer views and a ranker that is not there (no model is loaded; every
    viewpoint scores neutrally, the documented fallback): the strata are what is tested."""
    for key, value in {"LGR_SIM_RENDERER": "tiny", "LGR_SIM_WIDTH": "64", "LGR_SIM_HEIGHT": "48",
                       "LGR_SIM_VIEWS": "4", "LGR_RANKER_BACKEND": "openai",
                       "LGR_RANKER_BASE_URL": f"http://127.0.0.1:{free_port()}", "LGR_RANKER_API_KEY": "none",
                       "LGR_RANKER_RETRIES": "0"}.items():
        monkeypatch.setenv(key, value)


def test_a_small_run_records_each_episodes_stratum_from_ground_truth(tmp_path, fast_env):
    out = tmp_path / "run"
    assert main(["--house", str(HOUSE), "--episodes", "3", "--policies", "random,nearest", "--seed", "4",
                 "--max-viewpoints", "3", "--pictures", "0", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    truth = GroundTruth(parse_house(read_house_json(HOUSE), HOUSE.stem), SimulatorConfig())
    expected = {e.episode_id: classify_episode(truth, e) for e in truth.episodes(HOUSE.stem, 3, 4)}
    assert len(results["episodes"]) == 6
    for episode in results["episodes"]:
        want = expected[episode["episode"]]
        assert (episode["stratum"], episode["wrong_branches"]) == (want.stratum, want.wrong_branches)
    table = results["strata"]
    assert sum(table["spl"]["nearest"][s]["n"] for s in ("start_room", "no_decision", "decision")
               if s in table["spl"]["nearest"]) == 3
    assert "## SPL by episode stratum and target group (all houses)" in (out / "summary.md").read_text()
    assert "nearest − random" in table["paired"]
