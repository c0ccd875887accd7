"""The `nanodet` detector: its decode and NMS on hand-made heads, the COCO -> vocabulary table,
the input, the shipped weights on a rendered view (RGB only), and weights that do not load."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from lgr_common.messages import HouseRef
from lgr_common.vocabulary import LABELS, TARGET_TYPES
from lgr_perception import LearnedConfig, PerceptionConfig, build_detector
from lgr_perception.confusion import DETECTABLE_TYPES
from lgr_perception.detector import available_detectors
from lgr_perception.nanodet.decode import (
    BINS, COCO_CLASSES, COCO_TYPES, Decoded, decode, distances, grid_sizes, nms,
)
from lgr_perception.nanodet.detector import (
    MEAN_BGR, STD_BGR, NanoDetDetector, camera_boxes, load_session, network_input, shipped_weights,
)
from lgr_simulator.simulator import Simulator

from tests.conftest import HOUSES
from tests.perception.rendered_views import rendered_views

SIZE = (64, 96)  # network input (height, width): grids 8x12, 4x6, 2x3


def _heads(size=SIZE):
    return [(np.zeros((r * c, 80), np.float32), np.zeros((r * c, 44), np.float32)) for r, c in grid_sizes(size)]


def _sides(left, top, right, bottom, sharp=40.0):
    """Side logits whose softmax puts (almost) all mass on the given bins."""
    reg = np.zeros(44, np.float32)
    for side, b in enumerate((left, top, right, bottom)):
        reg[side * BINS + b] = sharp
    return reg


def test_distance_is_the_expectation_over_the_bins():
    reg = np.zeros((2, 44), np.float32)
    reg[0] = _sides(0, 3, 7, 10)
    reg[1, :BINS] = 0.0  # uniform: the middle bin, 5
    reg[1, BINS:2 * BINS] = -np.inf
    reg[1, BINS] = reg[1, BINS + 4] = 0.0  # two equal bins, nothing elsewhere: halfway between them
    reg[1, 2 * BINS:] = -np.inf
    reg[1, 2 * BINS + 1] = reg[1, 3 * BINS + 9] = 0.0
    d = distances(reg)
    np.testing.assert_allclose(d[0], [0, 3, 7, 10], atol=1e-6)
    np.testing.assert_allclose(d[1], [5, 2, 1, 9], atol=1e-4)


def test_a_cell_gives_its_box_from_its_centre_and_stride():
    heads = _heads()
    cls, reg = heads[1]  # stride 16, 4 rows x 6 cols
    cell = 2 * 6 + 3  # row 2, col 3: centre (56, 40)
    cls[cell, 56] = 0.9  # chair
    reg[cell] = _sides(1, 2, 3, 1)
    found = decode(heads, SIZE, score_threshold=0.5)
    assert isinstance(found, Decoded) and len(found) == 1
    np.testing.assert_allclose(found.boxes[0], [56 - 16, 40 - 32, 56 + 48, 40 + 16], atol=1e-4)
    assert found.classes.tolist() == [56] and found.scores[0] == pytest.approx(0.9)


def test_threshold_unmapped_classes_and_nms_per_class():
    heads = _heads()
    cls, reg = heads[0]  # stride 8, 8 rows x 12 cols
    a, b, c = 3 * 12 + 4, 3 * 12 + 5, 6 * 12 + 10
    for cell in (a, b, c):
        reg[cell] = _sides(2, 2, 2, 2)  # 32 x 32 boxes; a's and b's are 8 px apart: IoU 0.6
    cls[a, 62] = 0.8  # tv
    cls[b, 62] = 0.7  # tv
    cls[b, 59] = 0.6  # bed on the second tv's box: another class, never suppressed by a tv
    cls[c, 0] = 0.99  # person: no ProcTHOR type, not decoded
    cls[c, 61] = 0.49  # toilet, below the threshold
    loose = decode(heads, SIZE, score_threshold=0.5, iou_threshold=0.65)
    assert [(COCO_CLASSES[k], round(float(s), 2)) for k, s in zip(loose.classes, loose.scores)] == [
        ("tv", 0.8), ("tv", 0.7), ("bed", 0.6)]
    tight = decode(heads, SIZE, score_threshold=0.5, iou_threshold=0.5)
    assert [COCO_CLASSES[k] for k in tight.classes] == ["tv", "bed"]
    np.testing.assert_allclose(tight.boxes[0], [36 - 16, 28 - 16, 36 + 16, 28 + 16], atol=1e-4)
    assert decode(heads, SIZE, 0.5, classes=[0]).classes.tolist() == [0]  # asked for: decoded
    assert len(decode(heads, SIZE, 0.995)) == 0
    assert len(decode(heads, SIZE, 0.5, max_detections=1)) == 1


def test_nms_keeps_the_best_and_what_does_not_overlap():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 10]], float)
    scores = np.array([0.5, 0.9, 0.7, 0.5])
    assert nms(boxes, scores, 0.5).tolist() == [1, 2]
    assert nms(boxes, scores, 0.99).tolist() == [1, 2, 0]  # identical boxes 0 and 3: IoU 1 > 0.99
    assert nms(np.zeros((0, 4)), np.zeros(0), 0.5).tolist() == []


def test_heads_that_do_not_fit_the_image_are_refused():
    heads = _heads()
    with pytest.raises(ValueError, match="stride 8"):
        decode(heads, (64, 128), 0.5)
    with pytest.raises(ValueError, match="3 strides"):
        decode(heads[:2], SIZE, 0.5)


def test_coco_labels_map_onto_our_vocabulary():
    assert len(COCO_CLASSES) == 80
    six = {COCO_CLASSES[k]: COCO_TYPES[k] for k in (56, 57, 58, 59, 61, 62)}
    assert six == {"chair": "Chair", "couch": "Sofa", "potted plant": "HousePlant", "bed": "Bed",
                   "toilet": "Toilet", "tv": "Television"}
    assert {t for t in COCO_TYPES.values() if t in TARGET_TYPES} == set(TARGET_TYPES)
    assert set(COCO_TYPES.values()) <= set(DETECTABLE_TYPES) and set(COCO_TYPES.values()) <= set(LABELS)
    assert len(set(COCO_TYPES.values())) == len(COCO_TYPES)


def test_the_input_is_resized_normalised_and_padded():
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[..., 0] = 255  # red
    batch = network_input([rgb, rgb], scale=1.3)
    assert batch.shape == (2, 3, 320, 416) and batch.dtype == np.float32
    np.testing.assert_allclose(batch[0, :, 100, 100], ((np.array([0, 0, 255.0]) - MEAN_BGR.ravel()) / STD_BGR.ravel()),
                               rtol=1e-5)  # BGR: red is the last channel
    assert not batch[:, :, 312:].any() and not batch[:, :, :, 416:].any()
    assert network_input([rgb], scale=1.0).shape == (1, 3, 256, 320)
    boxes = camera_boxes(Decoded(np.array([[-5.0, 13.0, 130.2, 400.0]]), np.ones(1), np.array([56])), 1.3, (240, 320))
    assert boxes.tolist() == [[0, 10, 101, 240]]


def test_the_plugins_are_registered():
    assert {"nanodet", "pretrained"} <= set(available_detectors())
    assert build_detector(PerceptionConfig(detector="pretrained")).name == "nanodet-fast"


def test_weights_that_do_not_load_are_a_clear_error(tmp_path):
    garbage = tmp_path / "broken.onnx"
    garbage.write_bytes(b"\x08\x07 not an onnx model at all")
    with pytest.raises(ValueError, match="broken.onnx is not an ONNX model"):
        build_detector(PerceptionConfig(detector="nanodet", learned=LearnedConfig(weights=str(garbage))))
    with pytest.raises(ValueError, match="no weights file"):
        load_session(tmp_path / "absent.onnx")


def test_the_service_stops_at_start_up_on_broken_weights(tmp_path, mesh):
    garbage = tmp_path / "broken.onnx"
    garbage.write_bytes(b"garbage")
    env = {**__import__("os").environ, **mesh.env("perception"), "LGR_PERCEPTION_DETECTOR": "nanodet",
           "LGR_PERCEPTION_WEIGHTS": str(garbage)}
    done = subprocess.run([sys.executable, "-m", "lgr_cli", "perception"], env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode != 0
    assert "broken.onnx is not an ONNX model" in done.stdout + done.stderr


@pytest.fixture(scope="module")
def views():
    return rendered_views(HOUSES / "procthor_kitchen_living_mq8.json", "nanodet-test", 2, "nanodet")


@pytest.mark.slow
def test_the_shipped_weights_detect_from_rgb_alone(views):
    assert shipped_weights().stat().st_size <= 20 * 2**20
    assert (shipped_weights().parent / "MODEL_CARD.md").is_file()
    detector = build_detector(PerceptionConfig(detector="nanodet", learned=LearnedConfig(min_score=0.05)))
    assert isinstance(detector, NanoDetDetector)
    found = detector.detect(views)
    blank = views.model_copy(update={"views": [v.model_copy(update={"instances": None, "instance_labels": {}})
                                               for v in views.views]})
    assert detector.detect(blank) == found
    assert found.detector.startswith("nanodet:") and len(found.views) == len(views.views) == 8
    detections = [d for v in found.views for d in v.detections]
    assert detections, "no box at all at a score of 0.05"
    for d in detections:
        x0, y0, x1, y1 = d.box
        assert 0 <= x0 <= x1 <= 320 and 0 <= y0 <= y1 <= 240 and d.pixel_area == (x1 - x0) * (y1 - y0)
        assert d.label in {LABELS[t] for t in COCO_TYPES.values()} and 0.05 <= d.score <= 1
    assert any(d.position is not None for d in detections)


def _large_near_targets(views, min_area: int = 3000, max_range_m: float = 3.0):
    """(view index, label, true box) of the targets a view shows large, near and whole (off the
    image border); the test's truth, from the instance layer, which the detector never reads."""
    from lgr_common import imaging
    from lgr_perception.segmentation import segment

    found = []
    for k, view in enumerate(views.views):
        ids = imaging.decode_instances(view.instances) if view.instances is not None else None
        if ids is None:
            continue
        labels = {int(i): t for i, t in view.instance_labels.items()}
        instances = segment(ids, labels, set(TARGET_TYPES), min_area)
        depth = imaging.decode_depth(view.depth)
        for i, t in enumerate(instances.types):
            x0, y0, x1, y1 = instances.boxes[i]
            if min(x0, y0) == 0 or x1 == ids.shape[1] or y1 == ids.shape[0]:
                continue
            near = depth[ids == instances.ids[i]]
            if np.isfinite(near).any() and np.nanmedian(near) <= max_range_m:
                found.append((k, LABELS[t], tuple(int(v) for v in instances.boxes[i])))
    return found


@pytest.mark.slow
def test_the_tuned_weights_find_large_near_targets_the_zero_shot_ones_miss():
    from lgr_perception.nanodet.decode import box_iou

    for name in ("nanodet-tuned.onnx", "nanodet-fast.onnx"):
        assert shipped_weights(name).is_file() and shipped_weights(name).stat().st_size <= 20 * 2**20, name
    detectors = {name: build_detector(PerceptionConfig(detector=name))
                 for name in ("nanodet-tuned", "nanodet-fast", "nanodet")}
    house = HOUSES / "procthor_4room_mq1.json"  # a tuning house
    sim = Simulator(robot_id="nanodet-tuned-test")
    found = dict.fromkeys(detectors, 0)
    targets_seen = 0
    try:
        sim.load_house(HouseRef(house_id=house.stem, path=str(house)))
        for i, pose in enumerate(sim.ground_truth.sample_poses(8, seed=5)):
            views = sim.views_at(pose.x, pose.z, episode_id="nanodet-tuned", viewpoint=i)
            targets = _large_near_targets(views)
            if not targets:
                continue
            targets_seen += len(targets)
            for name, detector in detectors.items():
                detections = detector.detect(views)
                for k, label, box in targets:
                    boxes = [d.box for d in detections.views[k].detections if d.label == label]
                    found[name] += bool(boxes) and max(box_iou(np.array(box, float), np.array(boxes, float))) >= 0.5
    finally:
        sim.close()
    assert targets_seen >= 4, "too few large near targets in the sampled views"
    for tuned in ("nanodet-tuned", "nanodet-fast"):
        assert found[tuned] >= targets_seen / 2 and found[tuned] > found["nanodet"], (found, targets_seen)
