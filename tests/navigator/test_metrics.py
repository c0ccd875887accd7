"""Episode measures: SPL and soft SPL of hand-made episodes against the formulas."""

from __future__ import annotations

import pytest

from lgr_common.messages import JudgeResult, NavigateResult
from lgr_navigator.metrics import MEASURES, EpisodeOutcome, measure, spl


def outcome(success: bool, l_star: float, driven: float, left: float = 0.0, wall: float = 1.5) -> EpisodeOutcome:
    judge = JudgeResult(episode_id="e", success=success, distance_to_success_m=left, path_length_m=driven,
                        shortest_path_m=l_star)
    # The robot stopped by its own decision (success needs that too: test_eval_protocol.py).
    navigate = NavigateResult(episode_id="e", viewpoints=7, ranker_calls=9, stop_reason="target_reached")
    return EpisodeOutcome(navigate, judge, wall)


def test_spl_of_hand_made_episodes_equals_the_formula() -> None:
    # Three episodes: success with a detour, success on the shortest path, failure.
    episodes = [outcome(True, 4.0, 10.0), outcome(True, 5.0, 5.0), outcome(False, 3.0, 2.0, left=1.2)]
    values = [measure(e)["spl"] for e in episodes]
    assert values == [pytest.approx(0.4), 1.0, 0.0]
    assert sum(values) / 3 == pytest.approx((1 * 4 / 10 + 1 * 5 / 5 + 0) / 3)
    # A path shorter than l* (cannot happen in a sound simulator) is clipped by max(l, l*).
    assert spl(True, 4.0, 3.0) == 1.0


def test_soft_spl_counts_progress_of_failures() -> None:
    failed = measure(outcome(False, 8.0, 10.0, left=2.0))
    assert failed["soft_spl"] == pytest.approx((1 - 2.0 / 8.0) * 8.0 / 10.0)
    assert failed["success"] == 0.0 and failed["distance_to_success_m"] == 2.0
    assert measure(outcome(False, 4.0, 4.0, left=9.0))["soft_spl"] == 0.0


def test_every_measure_has_reset_update_get() -> None:
    values = measure(outcome(True, 4.0, 8.0))
    assert list(values) == list(MEASURES)
    assert values["viewpoints"] == 7 and values["ranker_calls"] == 9 and values["wall_s"] == 1.5
    assert values["path_length_m"] == 8.0 and values["shortest_path_m"] == 4.0
    metric = MEASURES["spl"]()
    metric.update(outcome(True, 4.0, 8.0))
    assert metric.get() == 0.5
    metric.reset()
    assert metric.get() == 0.0
