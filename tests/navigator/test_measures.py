"""Episode measures: SPL and soft SPL of hand-made episodes against the formulas; the registry."""

from __future__ import annotations

import pytest

from lgr_common.messages import JudgeResult, NavigateResult
from lgr_navigator.measures import MEASURES, EpisodeOutcome, measure_episode, spl


def outcome(success: bool, l_star: float, driven: float, left: float = 0.0, wall: float = 1.5) -> EpisodeOutcome:
    judge = JudgeResult(episode_id="e", success=success, distance_to_success_m=left, path_length_m=driven,
                        shortest_path_m=l_star)
    # The robot stopped by its own decision (success needs that too: test_eval_protocol.py).
    navigate = NavigateResult(episode_id="e", viewpoints=7, ranker_calls=9, stop_reason="target_reached")
    return EpisodeOutcome(navigate, judge, wall)


def test_spl_of_hand_made_episodes_equals_the_formula() -> None:
    # Three episodes: success with a detour, success on the shortest path, failure.
    episodes = [outcome(True, 4.0, 10.0), outcome(True, 5.0, 5.0), outcome(False, 3.0, 2.0, left=1.2)]
    values = [measure_episode(e)["spl"] for e in episodes]
    assert values == [pytest.approx(0.4), 1.0, 0.0]
    assert sum(values) / 3 == pytest.approx((1 * 4 / 10 + 1 * 5 / 5 + 0) / 3)
    # A path shorter than l* (cannot happen in a sound simulator) is clipped by max(l, l*).
    assert spl(True, 4.0, 3.0) == 1.0


def test_soft_spl_counts_progress_of_failures() -> None:
    failed = measure_episode(outcome(False, 8.0, 10.0, left=2.0))
    assert failed["soft_spl"] == pytest.approx((1 - 2.0 / 8.0) * 8.0 / 10.0)
    assert failed["success"] == 0.0 and failed["distance_to_success_m"] == 2.0
    assert measure_episode(outcome(False, 4.0, 4.0, left=9.0))["soft_spl"] == 0.0


def test_every_registered_measure_is_a_value_of_the_episode() -> None:
    values = measure_episode(outcome(True, 4.0, 8.0))
    assert list(values) == list(MEASURES)
    assert values["viewpoints"] == 7 and values["ranker_calls"] == 9 and values["wall_s"] == 1.5
    assert values["path_length_m"] == 8.0 and values["shortest_path_m"] == 4.0
    assert values["success"] is True and values["spl"] == 0.5 and values["stop_reason"] == "target_reached"
    assert measure_episode(outcome(True, 4.0, 8.0), ("spl", "bumps")) == {"spl": 0.5, "bumps": 0}


def test_a_new_measure_is_one_function_and_a_name_is_registered_once(monkeypatch) -> None:
    monkeypatch.setattr("lgr_navigator.measures.MEASURES", dict(MEASURES))
    from lgr_navigator import measures

    @measures.measure("detour_m", float)
    def detour(o: EpisodeOutcome) -> float:
        return o.judge.path_length_m - o.judge.shortest_path_m

    assert measures.measure_episode(outcome(True, 4.0, 8.0))["detour_m"] == 4.0
    with pytest.raises(ValueError, match="twice"):
        measures.measure("spl", float)(detour)


def test_a_measure_may_read_what_the_backend_noted(monkeypatch) -> None:
    monkeypatch.setattr("lgr_navigator.measures.MEASURES", dict(MEASURES))
    from lgr_navigator import measures

    measures.measure("seen_from_m", float | None, required=False)(lambda o: o.notes.get("seen_from_m"))
    noted = EpisodeOutcome(outcome(True, 4.0, 8.0).navigate, outcome(True, 4.0, 8.0).judge, 1.0, {"seen_from_m": 3.0})
    assert measures.measure_episode(noted)["seen_from_m"] == 3.0
    assert measures.measure_episode(outcome(True, 4.0, 8.0))["seen_from_m"] is None
