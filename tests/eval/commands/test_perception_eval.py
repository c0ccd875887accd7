"""`lgr perception eval`: detection quality as JSON, the same for the same arguments."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.conftest import HOUSES, REPO

HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lgr_cli", "perception", "eval", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120, check=False)


def test_prints_precision_recall_per_type_and_the_median_localisation_error():
    first = run("--house", str(HOUSE), "--samples", "3", "--seed", "5")
    assert first.returncode == 0, first.stderr
    report = json.loads(first.stdout)
    assert (report["house"], report["samples"], report["views"], report["seed"]) == (HOUSE.stem, 3, 24, 5)
    assert report["detector"] == "semantic:default" and report["noise"]["name"] == "default"
    assert 0.0 <= report["median_localisation_error_m"] < 0.15
    assert 0.0 < report["precision"] <= 1.0 and 0.0 < report["recall"] < 1.0
    assert report["per_type"], "no type was seen"
    for row in report["per_type"].values():
        assert set(row) == {"precision", "recall", "ap50", "tp", "fp", "visible", "median_localisation_error_m"}
        assert row["recall"] is None or row["recall"] == round(row["tp"] / row["visible"], 4)
    assert sum(row["visible"] for row in report["per_type"].values()) == report["visible"]
    assert report["iou"] == "mask" and list(report["by_range"]) == ["<2m", "2-4m", ">4m"]
    assert sum(row["visible"] for rows in report["by_range"].values() for row in rows.values()) == report["visible"]
    targets = report["targets_within_3m"]
    assert set(targets) == {"all", "bed", "chair", "house plant", "sofa", "television", "toilet"}
    assert targets["all"]["visible"] == sum(targets[t]["visible"] for t in targets if t != "all")
    again = run("--house", str(HOUSE), "--samples", "3", "--seed", "5")
    assert again.stdout == first.stdout


def test_the_perfect_detector_finds_exactly_the_visible_objects():
    result = run("--house", str(HOUSE), "--samples", "2", "--seed", "1", "--noise", "perfect")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["precision"] == 1.0 and report["recall"] == 1.0 and report["false_positives"] == 0
    assert all(row["ap50"] == 1.0 for row in report["per_type"].values())
    assert report["noise"]["half_recall_range_m"] == "inf"


def test_a_missing_house_is_a_usage_error():
    result = run("--house", "no/such/house.json")
    assert result.returncode == 2
    assert "--house no/such/house.json: no such file" in result.stderr


def test_a_malformed_house_is_reported_with_its_file_and_path(tmp_path):
    house = tmp_path / "bad.json"
    house.write_text('{"rooms": []}')
    result = run("--house", str(house))
    assert result.returncode == 1
    assert f"lgr perception eval: {house}: $.rooms:" in result.stderr
