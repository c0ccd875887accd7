"""`lgr eval --sequence`: a small in-process sequence in a tiny house, memory on and off, two
robots taking turns: the first query is the same search either way, the second is found by
memory, by the robot that did not record it (knowledge transfer), starting from the site map the
first built; `--resume` keeps whole sequences and reruns one cut short."""

from __future__ import annotations

import json

import pytest

from lgr_eval.commands.eval import main
from lgr_eval.episodes.tasks import EpisodeRecord
from lgr_eval.studies.sequences import resumed_sequences

from tests.simulator.houses import two_rooms



@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setenv("LGR_SIM_RENDERER", "tiny")
    monkeypatch.setenv("LGR_SIM_MESHES", "false")
    monkeypatch.setenv("LGR_PERCEPTION_NOISE", "perfect")


@pytest.mark.slow  # four in-process episodes (the ranker's model loads once)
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
    # Query 2 with memory starts from the site map query 1 built; without, from an empty grid.
    assert episodes[(True, 1)]["site_map_cells"] == 0 and episodes[(True, 2)]["site_map_cells"] > 0
    assert episodes[(False, 2)]["site_map_cells"] == 0 and episodes[(True, 2)]["memory_tries"] == 1


def test_sequence_arguments_are_checked(tmp_path, capsys):
    house = tmp_path / "h.json"
    house.write_text(json.dumps(two_rooms()))
    for bad in (["--memory", "maybe"], ["--move-prob", "2"], ["--jobs", "2"], ["--robots", "0"]):
        with pytest.raises(SystemExit):
            main(["--house", str(house), "--sequence", "2", "--out", str(tmp_path / "o"), *bad])
    assert "--memory" in capsys.readouterr().err


def _record(house: str, sequence: int, memory: bool, index: int) -> EpisodeRecord:
    return EpisodeRecord(house=house, episode=f"{house}-s0-q{sequence:03d}-{index}", policy="lgr-fused",
                         target="toilet", success=True, spl=0.5, path_length_m=4.0, shortest_path_m=2.0, viewpoints=3,
                         ranker_calls=3, wall_s=1.0, soft_spl=0.5, distance_to_success_m=0.0,
                         stop_reason="target_reached", target_seen=True, bumps=0, found_by="lgr", query_index=index,
                         sequence=sequence, memory=memory, robot="eval0", moved=0)


def test_resume_keeps_whole_sequences_only(tmp_path):
    journal = tmp_path / "episodes.jsonl"
    assert resumed_sequences(journal, 2) == {}
    records = [_record("h", 0, True, 1), _record("h", 0, True, 2), _record("h", 0, False, 1),  # cut short
               _record("h", 1, True, 2), _record("h", 1, True, 1)]  # whole, written out of order
    journal.write_text("".join(json.dumps(r.to_json()) + "\n" for r in records))
    kept = resumed_sequences(journal, 2)
    assert sorted(kept) == [("h", 0, "lgr-fused", True), ("h", 1, "lgr-fused", True)]
    assert [r.query_index for r in kept[("h", 1, "lgr-fused", True)]] == [1, 2]
    assert resumed_sequences(journal, 3) == {}  # a longer sequence than the journal's: nothing is whole
