"""`lgr eval --sequence`: a small in-process sequence in a tiny house, memory on and off, two
robots taking turns: the first query is the same search either way, the second is found by
memory, by the robot that did not record it (knowledge transfer)."""

from __future__ import annotations

import json

import pytest

from lgr_cli.evaluation.episodes import main

from tests.simulator.houses import two_rooms

pytestmark = pytest.mark.slow  # four in-process episodes (the ranker's model loads once)


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setenv("LGR_SIM_RENDERER", "tiny")
    monkeypatch.setenv("LGR_SIM_MESHES", "false")
    monkeypatch.setenv("LGR_PERCEPTION_NOISE", "perfect")


def test_two_queries_memory_on_and_off_two_robots(tmp_path, tiny, capsys):
    house = tmp_path / "tiny_two_rooms.json"
    house.write_text(json.dumps(two_rooms()))  # a living room and a bathroom with a toilet
    out = tmp_path / "out"
    code = main(["--house", str(house), "--episodes", "1", "--sequence", "2", "--memory", "on,off", "--robots", "2",
                 "--policies", "lgr-fused", "--seed", "0", "--pictures", "0", "--max-viewpoints", "20",
                 "--out", str(out)])
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    episodes = {(e["memory"], e["query_index"]): e for e in results["episodes"]}
    assert sorted(episodes) == [(False, 1), (False, 2), (True, 1), (True, 2)]
    assert [episodes[(True, k)]["robot"] for k in (1, 2)] == ["eval0", "eval1"]
    for e in episodes.values():
        assert e["target"] == "toilet" and e["sequence"] == 0 and e["moved"] == 0
    # Query 1: the memory is empty, so the search is LGR's either way, metric for metric.
    on, off = episodes[(True, 1)], episodes[(False, 1)]
    assert on["found_by"] == off["found_by"] == "lgr" and on["success"]
    assert {k: v for k, v in on.items() if k not in ("wall_s", "memory")} == \
        {k: v for k, v in off.items() if k not in ("wall_s", "memory")}
    # Query 2: robot eval1 goes where eval0 saw the toilet.
    assert episodes[(True, 2)]["found_by"] == "memory" and episodes[(True, 2)]["success"]
    assert episodes[(False, 2)]["found_by"] == "lgr"
    summary = results["summary"]["by_query"]["lgr-fused"]
    assert summary["on"]["2"]["found_by"] == {"memory": 1, "lgr": 0}
    assert "query 2..N" in (out / "summary.md").read_text()
    assert "SPL by query index" in capsys.readouterr().out


def test_sequence_arguments_are_checked(tmp_path, capsys):
    house = tmp_path / "h.json"
    house.write_text(json.dumps(two_rooms()))
    for bad in (["--memory", "maybe"], ["--move-prob", "2"], ["--jobs", "2"], ["--robots", "0"]):
        with pytest.raises(SystemExit):
            main(["--house", str(house), "--sequence", "2", "--out", str(tmp_path / "o"), *bad])
    assert "--memory" in capsys.readouterr().err
