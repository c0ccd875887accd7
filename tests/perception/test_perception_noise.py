"""The noise model of the `semantic` detector: recall against area and range, label confusion,
false positives, the `perfect` preset, and seeded determinism."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest
from lgr_common import imaging
from lgr_common.vocabulary import LABELS, NOT_OBJECTS, label_of
from lgr_perception import NoiseModel, PerceptionConfig, build_detector, noise_preset
from lgr_perception.confusion import CONFUSABLE, CONFUSION_GROUPS, DETECTABLE_TYPES
from lgr_perception.noise import FALSE_POSITIVE_SCORE_SPAN, confused_types, detection_probability
from lgr_perception.segmentation import segment

from tests.perception.perception_scenes import Box, views_message, with_episode

DEFAULT = noise_preset("default")
PERFECT = noise_preset("perfect")
VOCABULARY = set(LABELS.values())


def detector(noise: NoiseModel, seed: int = 0):
    return build_detector(PerceptionConfig(noise=noise, seed=seed))


def recall(boxes: list[Box], label: str, noise: NoiseModel, episodes: int = 150, z: float = 0.0) -> float:
    """Share of `episodes` noise draws in which the single-view scene's `label` is detected."""
    message = views_message(boxes, z=z, headings=(0.0,))
    det = detector(noise)
    hits = sum(label in det.detect(with_episode(message, f"ep{i}")).objects(0) for i in range(episodes))
    return hits / episodes


def test_recall_falls_with_range_under_the_default_model():
    ranges = (1.5, 2.5, 3.5, 4.5)
    recalls = [recall([Box.at(1, "Chair", 0.0, r, (0.5, 0.9, 0.5))], "chair", DEFAULT) for r in ranges]
    assert all(a > b for a, b in pairwise(recalls)), recalls
    assert recalls[0] > 0.8 and recalls[-1] < recalls[0] - 0.3, recalls


def test_recall_falls_with_range_alone_as_configured():
    # the box grows with its range so that its pixel area stays the same: only the range term acts
    def scene(r: float) -> list[Box]:
        return [Box.at(1, "Sofa", 0.0, r, (0.4 * r, 0.25 * r, 0.1), y0=0.88 - 0.125 * r)]

    near, far = (recall(scene(r), "sofa", DEFAULT) for r in (1.5, 4.8))
    assert near > 0.85 and far < 0.45, (near, far)
    flat = DEFAULT.replace(half_recall_range_m=float("inf"))
    near, far = (recall(scene(r), "sofa", flat) for r in (1.5, 4.8))
    assert abs(near - far) < 0.1, (near, far)


def test_recall_falls_with_pixel_area():
    big = recall([Box.at(1, "Sofa", 0.0, 2.0, (2.0, 0.9, 0.9))], "sofa", DEFAULT)
    small = recall([Box.at(1, "Apple", 0.0, 2.0, (0.1, 0.1, 0.1), y0=0.83)], "apple", DEFAULT)
    assert big > 0.85 and small < 0.5, (big, small)


def test_detection_probability_follows_the_documented_formula():
    noise = NoiseModel(max_recall=0.9, half_recall_area_px=400, area_slope=2.0, half_recall_range_m=4.0,
                       range_scale_m=0.5, min_pixel_area=50)
    p = detection_probability(noise, np.array([400.0, 40.0, 1e9]), np.array([4.0, 1.0, 0.0]))
    assert p[0] == pytest.approx(0.9 * 0.5 * 0.5)
    assert p[1] == 0.0  # below the minimum area
    assert p[2] == pytest.approx(0.9, abs=1e-3)


def test_objects_below_the_minimum_area_are_never_detected():
    # an apple 4 m away covers ~30 pixels: never detected, not even by the perfect detector
    apple = [Box.at(1, "Apple", 0.0, 4.0, (0.06, 0.06, 0.06), y0=0.85)]
    assert recall(apple, "apple", PERFECT, episodes=5) == 0.0
    assert recall(apple, "apple", PERFECT.replace(min_pixel_area=10), episodes=5) == 1.0


SCENE = [
    Box.at(1, "Chair", 0.4, 2.0, (0.5, 0.9, 0.5)),
    Box.at(2, "Sofa", -1.0, 3.0, (1.8, 0.9, 0.9)),
    Box.at(3, "Toilet", 2.0, 0.3, (0.4, 0.8, 0.6)),
    Box.at(4, "Television", -2.0, -1.0, (0.1, 0.5, 0.8), y0=0.6),
    Box.at(5, "DiningTable", 0.5, -2.5, (1.2, 0.75, 0.8)),
    Box.at(6, "Window", -2.5, 1.5, (0.05, 1.0, 1.0), y0=0.5),
    Box.at(7, "HousePlant", 1.5, -1.5, (0.4, 0.8, 0.4)),
    Box.at(8, "Bed", -0.5, -4.0, (1.6, 0.6, 0.6)),
]


def test_perfect_detects_every_visible_object_once_with_its_true_label():
    message = views_message(SCENE)
    detections = detector(PERFECT).detect(message)
    for view, found in zip(message.views, detections.views):
        ids = imaging.decode_instances(view.instances)
        visible = {view.instance_labels[i] for i in np.unique(ids) if i and (ids == i).sum() >= PERFECT.min_pixel_area}
        expected = sorted(label_of(t) for t in visible if t not in NOT_OBJECTS)
        assert sorted(d.label for d in found.detections) == expected
        assert all(d.score == 1.0 for d in found.detections)
    assert "window" not in {d.label for v in detections.views for d in v.detections}
    assert sum(len(v.detections) for v in detections.views) >= 7


def test_unknown_types_and_unlabelled_ids_are_structure():
    boxes = [Box.at(1, "Spaceship", 0.0, 2.0, (1.0, 1.0, 1.0)), Box.at(2, "Chair", 1.0, 2.5, (0.5, 0.9, 0.5))]
    message = views_message(boxes, headings=(0.0,))
    view = message.views[0]
    unlabelled = message.model_copy(update={"views": [view.model_copy(update={"instance_labels": {1: "Spaceship"}})]})
    assert detector(PERFECT).detect(message).objects(0) == ["chair"]
    assert detector(PERFECT).detect(unlabelled).objects(0) == []


def test_the_confusion_table_stays_inside_the_vocabulary():
    members = {t for group in CONFUSION_GROUPS for t in group}
    assert members <= set(DETECTABLE_TYPES)
    assert not members & NOT_OBJECTS
    assert set(DETECTABLE_TYPES) == set(LABELS) - NOT_OBJECTS
    for t, similar in CONFUSABLE.items():
        assert t not in similar and similar
        for pick in np.linspace(0.0, 0.999, 25):
            (out,) = confused_types(DEFAULT.replace(confusion_rate=1.0), [t], np.zeros(1), np.array([pick]))
            assert out in similar and label_of(out) in VOCABULARY


def test_confusion_never_produces_a_label_outside_the_vocabulary():
    always = PERFECT.replace(confusion_rate=1.0)
    message = views_message(SCENE)
    truth = {}  # (view, box) -> true type, from the segmentation
    for view in message.views:
        instances = segment(imaging.decode_instances(view.instances), view.instance_labels, DETECTABLE_TYPES, 1)
        truth.update({(view.index, tuple(map(int, b))): t for b, t in zip(instances.boxes, instances.types)})
    det = detector(always)
    seen = set()
    for i in range(20):
        for view in det.detect(with_episode(message, f"ep{i}")).views:
            for d in view.detections:
                true_type = truth[(view.index, d.box)]
                assert d.label in VOCABULARY
                if true_type in CONFUSABLE:  # swapped for a similar type, always
                    assert d.label in {label_of(t) for t in CONFUSABLE[true_type]}
                else:  # nothing looks like it: kept
                    assert d.label == label_of(true_type)
                seen.add(d.label)
    assert {"toilet", "house plant"} <= seen
    assert seen & {"armchair", "stool"} and seen & {"laptop", "desktop computer"} and "dog bed" in seen


def test_confusion_happens_at_the_configured_rate():
    noise = PERFECT.replace(confusion_rate=0.3)
    message = views_message([Box.at(1, "Chair", 0.0, 2.0, (0.5, 0.9, 0.5))], headings=(0.0,))
    det = detector(noise)
    labels = [det.detect(with_episode(message, f"ep{i}")).objects(0)[0] for i in range(600)]
    rate = sum(label != "chair" for label in labels) / len(labels)
    assert 0.25 < rate < 0.35, rate


def test_false_positives_are_vocabulary_labels_on_real_surfaces():
    wall = Box.at(9, "Window", 0.0, 4.0, (8.0, 2.5, 0.1))  # a building part: never reported itself
    noise = PERFECT.replace(false_positives_per_view=2.0)
    message = views_message([wall], headings=(0.0,))
    det = detector(noise)
    found = [d for i in range(100) for d in det.detect(with_episode(message, f"ep{i}")).views[0].detections]
    assert 150 < len(found) < 250  # Poisson(2) per view over 100 views
    assert {d.label for d in found} <= VOCABULARY and len({d.label for d in found}) > 40
    for d in found:
        _, y, z = d.position
        on_floor, on_wall = abs(y) < 0.05, abs(z - 3.95) < 0.05
        assert on_floor or on_wall or (0 <= y <= 2.5 and 0 < z < 3.96)
        assert d.range_m <= 5.0 and d.pixel_area > 0
        assert 0.5 <= d.score <= 0.5 + FALSE_POSITIVE_SCORE_SPAN * 0.5 + 1e-9
    assert sum(abs(d.position[1]) < 0.05 or abs(d.position[2] - 3.95) < 0.05 for d in found) > 0.8 * len(found)


def test_the_default_model_is_noisy_and_perfect_is_not():
    message = views_message(SCENE)
    perfect = [detector(PERFECT).detect(with_episode(message, f"ep{i}")) for i in range(10)]
    assert all(p.views == perfect[0].views for p in perfect)
    noisy = [detector(DEFAULT).detect(with_episode(message, f"ep{i}")) for i in range(10)]
    assert any(n.views != perfect[0].views for n in noisy)
    scores = [d.score for n in noisy for v in n.views for d in v.detections]
    assert all(0.5 <= s <= 1.0 for s in scores) and min(scores) < 0.95


def test_identical_seeds_give_identical_detections():
    message = views_message(SCENE, episode_id="episode-7", viewpoint=3)
    noise = DEFAULT.replace(confusion_rate=0.3, false_positives_per_view=1.0)
    first = detector(noise, seed=11).detect(message)
    other = detector(noise, seed=11)
    other.detect(views_message(SCENE, episode_id="another"))  # history does not matter
    assert other.detect(message) == first
    assert first.model_dump_json() == detector(noise, seed=11).detect(message).model_dump_json()
    assert detector(noise, seed=12).detect(message) != first
    assert detector(noise, seed=11).detect(with_episode(message, "episode-8", 3)).views != first.views
    assert detector(noise, seed=11).detect(with_episode(message, "episode-7", 4)).views != first.views


def test_fitting_the_noise_model_recovers_the_model_that_made_the_records():
    from lgr_perception.calibration import fit_noise_model
    from lgr_perception.config import NoiseModel
    from lgr_perception.noise import detection_probability

    truth = NoiseModel(max_recall=0.85, half_recall_area_px=600.0, area_slope=1.2, half_recall_range_m=3.5,
                       range_scale_m=0.5)
    rng = np.random.default_rng(0)
    area = np.exp(rng.uniform(np.log(50), np.log(20000), 20000))
    range_m = rng.uniform(0.3, 5.0, 20000)
    detected = rng.random(20000) < detection_probability(truth, area, range_m)
    fitted = fit_noise_model(area, range_m, detected, confused=8, lookalike_detections=100, false_positives=30,
                             views=300)
    assert fitted.name == "calibrated"
    assert abs(fitted.max_recall - 0.85) < 0.03 and abs(fitted.half_recall_area_px - 600) < 60
    assert abs(fitted.area_slope - 1.2) < 0.1 and abs(fitted.half_recall_range_m - 3.5) < 0.15
    assert abs(fitted.range_scale_m - 0.5) < 0.1
    assert fitted.confusion_rate == 0.08 and fitted.false_positives_per_view == 0.1
