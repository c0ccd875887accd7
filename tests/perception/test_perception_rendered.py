"""The semantic detector on views the simulator renders, in both example houses: the perfect
setting localises every object on its footprint, and recall falls with range by default."""

from __future__ import annotations

import pytest
from lgr_eval.studies.perception import evaluate
from lgr_perception import PerceptionConfig, noise_preset
from lgr_simulator.simulator import Simulator

from tests.conftest import HOUSES

pytestmark = pytest.mark.slow
EXAMPLE_HOUSES = ["procthor_4room_mq1.json", "procthor_kitchen_living_mq8.json"]


@pytest.fixture(scope="module")
def simulator():
    sim = Simulator(robot_id="perception-test")
    yield sim
    sim.close()


@pytest.mark.parametrize("house", EXAMPLE_HOUSES)
def test_perfect_detections_are_localised_within_15_cm(simulator, house):
    report = evaluate(HOUSES / house, samples=12, seed=3, config=PerceptionConfig(noise=noise_preset("perfect")),
                      simulator=simulator)
    assert report["true_positives"] - report["true_positives_without_position"] > 100
    assert report["median_localisation_error_m"] < 0.15
    assert report["p90_localisation_error_m"] < 0.15
    assert all(t["median_localisation_error_m"] is None or t["median_localisation_error_m"] < 0.15
               for t in report["per_type"].values())
    # the perfect detector finds exactly the visible instances
    assert report["precision"] == 1.0 and report["recall"] == 1.0


@pytest.mark.parametrize("house", EXAMPLE_HOUSES)
def test_recall_falls_with_range_on_rendered_views(simulator, house):
    report = evaluate(HOUSES / house, samples=12, seed=3, config=PerceptionConfig(seed=3), simulator=simulator)
    by_range = report["recall_by_range_m"]
    near, far = by_range["0-1"]["recall"], max(by_range[b]["recall"] for b in ("3-4", "4-5") if b in by_range)
    assert near > far + 0.2, by_range
    assert 0.0 < report["recall"] < 0.9 and report["precision"] < 1.0
