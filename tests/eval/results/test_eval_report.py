"""results.json and summary.md of `lgr eval`: the DESIGN §7 shape, bootstrap intervals, the
paper's Table A layout."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lgr_eval.results.report import bootstrap_ci, summarise, summary_markdown, write_results
from lgr_eval.episodes.tasks import EpisodeRecord

EPISODE_KEYS = {"house", "episode", "policy", "target", "success", "spl", "path_length_m", "shortest_path_m",
                "viewpoints", "ranker_calls", "wall_s"}


def record(house: str, index: int, policy: str, spl: float) -> EpisodeRecord:
    return EpisodeRecord(house=house, episode=f"{house}-e{index}", policy=policy, target="toilet", success=spl > 0,
                         spl=spl, path_length_m=10.0, shortest_path_m=5.0, viewpoints=6, ranker_calls=8, wall_s=1.0,
                         soft_spl=spl, distance_to_success_m=0.0 if spl > 0 else 2.0, stop_reason="target_reached",
                         target_seen=spl > 0, bumps=0)


RECORDS = [record(h, i, p, spl) for h in ("houseA", "houseB") for i in range(4)
           for p, spl in (("random", 0.25 * (i % 2)), ("lgr-fused", 0.5))]


def test_bootstrap_interval_brackets_the_mean_and_is_reproducible() -> None:
    values = list(np.random.default_rng(3).random(60))
    low, high = bootstrap_ci(values)
    assert low < np.mean(values) < high
    assert (low, high) == bootstrap_ci(values)
    # Roughly mean ± 1.96 standard errors for a sample this size.
    half = 1.96 * np.std(values, ddof=1) / np.sqrt(len(values))
    assert high - low == pytest.approx(2 * half, rel=0.25)
    assert bootstrap_ci([1.0, 1.0, 1.0]) == (1.0, 1.0)


def test_summary_is_per_house_and_policy_plus_all_houses() -> None:
    summary = summarise(RECORDS)
    assert list(summary) == ["houseA", "houseB", "all"]
    assert summary["houseA"]["random"]["spl"] == pytest.approx(0.125)
    assert summary["houseA"]["random"]["success_rate"] == 0.5
    assert summary["all"]["lgr-fused"]["n"] == 8 and summary["all"]["lgr-fused"]["spl"] == 0.5
    assert {"spl", "success_rate", "n"} <= set(summary["houseB"]["random"])


def test_results_json_and_summary_md_are_written(tmp_path) -> None:
    write_results(tmp_path, RECORDS, {"command": "lgr eval …", "seed": 0, "mode": "inprocess"})
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) >= {"episodes", "summary"}
    assert all(EPISODE_KEYS <= set(e) for e in results["episodes"]) and len(results["episodes"]) == 16
    markdown = (tmp_path / "summary.md").read_text()
    assert markdown == summary_markdown(results["summary"], {"command": "lgr eval …", "seed": 0, "mode": "inprocess"},
                                        results["paired_vs_random"])
    table = [line for line in markdown.splitlines() if line.startswith("| ")]
    # Three tables (SPL, success rate, paired SPL - random): header + one row per policy (but
    # random in the last), columns = houses + all.
    assert table[0] == "| policy | houseA | houseB | all |" and len(table) == 8
    assert results["paired_vs_random"]["all"]["lgr-fused"]["n"] == 8
    assert table[1].startswith("| random | 0.125 [")
    assert "| lgr-fused | 0.500 [0.50, 0.50]" in markdown


def test_compare_pairs_two_named_policies_per_house_and_overall(tmp_path) -> None:
    # `--compare A:B`: the paired difference of A against B over the same episodes, beside (not
    # instead of) the one against random.
    records = RECORDS + [record(h, i, "lgr-fused@frontier", 0.5 - 0.1 * (h == "houseA"))
                         for h in ("houseA", "houseB") for i in range(4)]
    results = write_results(tmp_path, records, {"command": "lgr eval …", "seed": 0, "mode": "inprocess"},
                            [("lgr-fused", "lgr-fused@frontier")])
    compared = results["compared"]
    name = "lgr-fused − lgr-fused@frontier"
    assert compared["houseA"][name]["diff"] == pytest.approx(0.1) and compared["houseB"][name]["diff"] == 0.0
    assert compared["all"][name]["diff"] == pytest.approx(0.05) and compared["all"][name]["n"] == 8
    assert set(results["paired_vs_random"]["all"]) == {"lgr-fused", "lgr-fused@frontier"}
    markdown = (tmp_path / "summary.md").read_text()
    assert "## SPL, paired comparisons (`--compare`)" in markdown
    assert f"| {name} | +0.100 [+0.100, +0.100] (+25%) | +0.000 [+0.000, +0.000] (+0%) | +0.050" in markdown
    # Without --compare there is no such key nor section.
    plain = write_results(tmp_path / "plain", records, {"command": "lgr eval …"})
    assert "compared" not in plain and "paired comparisons" not in (tmp_path / "plain" / "summary.md").read_text()
