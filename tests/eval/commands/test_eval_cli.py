"""`lgr eval` arguments and its task list: the same episodes for every policy."""

from __future__ import annotations

import pytest

from lgr_eval.commands.eval import parse_args, plan
from lgr_eval.episodes.plan import house_ref, make_tasks
from lgr_common.messages import EpisodeSpec, RobotPose

from tests.conftest import HOUSES

HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"


def test_bad_arguments_are_refused(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as unknown:
        parse_args(["--house", str(HOUSE), "--out", str(tmp_path), "--policies", "random,teleport"])
    assert unknown.value.code == 2 and "teleport" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_args(["--house", str(tmp_path / "missing.json"), "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        parse_args(["--house", str(HOUSE), "--out", str(tmp_path), "--jobs", "0"])
    for compare in ("lgr-fused", "lgr-fused:nearest", "random:random"):
        with pytest.raises(SystemExit):
            parse_args(["--house", str(HOUSE), "--out", str(tmp_path), "--policies", "random,lgr-fused",
                        "--compare", compare])
        assert "--compare" in capsys.readouterr().err
    args = parse_args(["--house", str(HOUSE), "--out", str(tmp_path),
                       "--policies", "random,lgr-fused,lgr-fused@frontier", "--compare", "lgr-fused:lgr-fused@frontier"])
    assert args.compare_pairs == [("lgr-fused", "lgr-fused@frontier")]


def spec(index: int) -> EpisodeSpec:
    return EpisodeSpec(house_id="h", index=index, episode_id=f"h-s0-e{index:03d}", start=RobotPose(x=1, z=1),
                       target="bed", target_type="Bed", shortest_path_m=4.0)


def test_every_policy_gets_the_same_episodes_in_episode_major_order(tmp_path) -> None:
    args = parse_args(["--house", str(HOUSE), "--out", str(tmp_path), "--policies", "random,lgr-fused",
                       "--pictures", "1", "--seed", "7"])
    ref = house_ref(HOUSE, inline=False)
    tasks = make_tasks(plan(args), {"h": (ref, [spec(0), spec(1), spec(2)])})
    assert [(t.spec.index, t.policy) for t in tasks] == [
        (0, "random"), (0, "lgr-fused"), (1, "random"), (1, "lgr-fused"), (2, "random"), (2, "lgr-fused")]
    assert len({t.episode_id for t in tasks}) == 6 and all(t.seed == 7 for t in tasks)
    assert [t.picture is not None for t in tasks] == [True, True, False, False, False, False]
    assert house_ref(HOUSE, inline=True).house["rooms"] and ref.path == str(HOUSE.resolve())


def test_the_journal_keeps_records_and_resume_runs_only_the_missing(tmp_path) -> None:
    from lgr_eval.episodes.journal import Journal
    from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask

    ref = house_ref(HOUSE, inline=False)
    tasks = [EpisodeTask(spec(i), ref, "random", 0) for i in range(3)]
    journal = Journal(tmp_path / "episodes.jsonl", resume=False)
    journal.add(EpisodeRecord.failed(tasks[1], "worker crashed"))
    resumed = Journal(tmp_path / "episodes.jsonl", resume=True)
    assert [t.spec.index for t in resumed.todo(tasks)] == [0, 2]
    assert resumed.records[("h-s0-e001", "random")].error == "worker crashed"
    assert Journal(tmp_path / "episodes.jsonl", resume=False).todo(tasks) == tasks  # a fresh run starts over
