"""`lgr eval --houses-from DIR|GLOB` and the `--executor` arguments: a folder or glob of house
JSONs, the houses that fail `lgr house check` left out with the reason, clear errors for
arguments that do not go together."""

from __future__ import annotations

import json
import shutil

import pytest

from lgr_eval.commands.eval import parse_args
from lgr_eval.episodes.houses import file_problem, houses_from, skip_failing

from tests.conftest import HOUSES
from tests.simulator.houses import two_rooms

GOOD = HOUSES / "procthor_kitchen_living_mq8.json"


@pytest.fixture
def folder(tmp_path):
    """A good house, one with a room without a door, one that is not JSON, and a file to ignore."""
    houses = tmp_path / "houses"
    houses.mkdir()
    shutil.copy(GOOD, houses / "a_good.json")
    (houses / "b_closed.json").write_text(json.dumps(two_rooms(door=False)))
    (houses / "c_broken.json").write_text("{not json")
    (houses / "notes.txt").write_text("not a house")
    return houses


def test_a_folder_gives_its_json_files_in_order_and_a_glob_its_matches(folder) -> None:
    assert [p.name for p in houses_from(str(folder))] == ["a_good.json", "b_closed.json", "c_broken.json"]
    assert [p.name for p in houses_from(str(folder / "[bc]_*.json"))] == ["b_closed.json", "c_broken.json"]
    assert [p.name for p in houses_from(str(folder.parent / "**" / "a_*.json"))] == ["a_good.json"]
    with pytest.raises(FileNotFoundError, match="no house JSON"):
        houses_from(str(folder / "*.yaml"))


def test_houses_that_fail_the_check_are_skipped_with_the_reason(folder) -> None:
    files = houses_from(str(folder))
    assert file_problem(files[0]) is None
    assert "room room|2 (Bathroom) is not reachable" in file_problem(files[1])
    assert "not valid JSON" in file_problem(files[2])
    extra = HOUSES / "procthor_4room_mq1.json"  # given with --house: not checked, kept
    kept, skipped = skip_failing([extra, *files], set(files))
    assert kept == [extra, files[0]]
    assert [s["house"] for s in skipped] == [str(files[1]), str(files[2])]


def test_houses_from_adds_to_house_and_refuses_two_houses_with_one_id(folder, tmp_path, capsys) -> None:
    args = parse_args(["--house", str(GOOD), "--houses-from", str(folder), "--out", str(tmp_path / "o")])
    assert [p.name for p in args.house] == [GOOD.name, "a_good.json", "b_closed.json", "c_broken.json"]
    assert args.checked_houses == set(houses_from(str(folder))) and args.executor == "local"
    twin = tmp_path / "twin"
    twin.mkdir()
    shutil.copy(GOOD, twin / GOOD.name)
    with pytest.raises(SystemExit):
        parse_args(["--house", str(GOOD), "--houses-from", str(twin), "--out", str(tmp_path / "o")])
    assert "two houses with the id 'procthor_kitchen_living_mq8'" in capsys.readouterr().err
    again = parse_args(["--house", str(GOOD), "--house", str(GOOD.resolve()), "--out", str(tmp_path / "o")])
    assert again.house == [GOOD]
    with pytest.raises(SystemExit):
        parse_args(["--houses-from", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")])
    assert "no house JSON there" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (["--ray-address", "127.0.0.1:6379"], "--ray-address needs --executor ray"),
    (["--executor", "ray", "--mode", "services"], "--executor ray runs --mode inprocess episodes"),
    (["--executor", "ray", "--record", "x.mcap"], "--rerun and --record need --executor local"),
    (["--executor", "ray", "--ray-task-timeout", "0"], "--ray-task-timeout > 0"),
])
def test_executor_arguments_that_do_not_go_together_are_refused(extra, message, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as refused:
        parse_args(["--house", str(GOOD), "--out", str(tmp_path), *extra])
    assert refused.value.code == 2 and message in capsys.readouterr().err
