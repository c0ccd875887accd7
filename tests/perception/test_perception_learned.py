"""The `learned` detector's machinery: dataset, training (seeded, resumable), instances, the
detector itself (never reads the instance layer), the shipped weights. Tiny data, a few steps:
these check the machinery, not the model's quality (`lgr perception eval` measures that)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from lgr_eval.studies import perception_dataset
from lgr_eval.studies.perception import average_precision
from lgr_common.geometry import angle_diff_deg
from lgr_common.vocabulary import LABELS, TARGET_TYPES
from lgr_perception import LearnedConfig, PerceptionConfig, build_detector
from lgr_perception.learned.detector import LearnedDetector, load_network, shipped_weights
from lgr_perception.learned.inputs import CLASSES, SCALE, class_map, downsample_rgb
from lgr_perception.learned.instances import InstanceConfig, extract
from lgr_perception.learned.model import Architecture, SegmentationNet, fold_batchnorm
from lgr_perception.learned.training import Dataset, train

from tests.conftest import HOUSES
from tests.perception.rendered_views import rendered_views

HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"  # a tuning house
TINY = Architecture(widths=(4, 8, 8, 8), decoder_width=4)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("dataset")
    perception_dataset.build([HOUSE], views_per_house=4, seed=0, out=out)
    return out


@pytest.fixture(scope="module")
def weights(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("weights") / "tiny.pt"
    train(dataset, out, epochs=1, seed=0, batch_size=2, validation=[], arch=TINY)
    return out


@pytest.fixture(scope="module")
def views():
    return rendered_views(HOUSE, "learned-test", 2, "learned")


def test_the_dataset_holds_views_masks_and_labels_at_the_networks_resolution(dataset):
    manifest = json.loads((dataset / "manifest.json").read_text())
    assert manifest["views"] == 4 and manifest["classes"] == list(CLASSES) and manifest["seed"] == 0
    assert [h["house_id"] for h in manifest["houses"]] == [HOUSE.stem]
    with np.load(dataset / manifest["houses"][0]["file"]) as shard:
        rgb, depth, ids, classes = shard["rgb"], shard["depth"], shard["instances"], shard["classes"]
    assert rgb.shape == (4, 240 // SCALE, 320 // SCALE, 3) and rgb.dtype == np.uint8
    assert depth.shape == ids.shape == classes.shape == (4, 120, 160)
    # every labelled pixel belongs to an instance, and an instance has one class
    assert not (classes[ids == 0]).any()
    for i in np.unique(ids[classes > 0]):
        assert len(np.unique(classes[ids == i])) == 1
    assert sum(manifest["pixels_per_class"].values()) == int((classes > 0).sum())


def test_report_houses_are_never_trained_on(tmp_path):
    report = HOUSES / "procthor_4room_zg2.json"
    with pytest.raises(ValueError, match="belongs to the report set"):
        perception_dataset.build([report], views_per_house=1, seed=0, out=tmp_path)


def test_the_cli_refuses_generated_report_seeds(tmp_path, capsys):
    from lgr_eval.commands.perception import dataset_main

    with pytest.raises(SystemExit) as stop:
        dataset_main(["--generated", "20-22", "--out", str(tmp_path)])
    assert stop.value.code == 2 and "seeds [21, 22] make report houses" in capsys.readouterr().err
    assert perception_dataset.parse_seeds("100-102,7") == [100, 101, 102, 7]


def test_class_map_and_downsampling():
    ids = np.array([[0, 1, 1, 2], [3, 3, 2, 2]], dtype=np.uint16)
    classes = class_map(ids, {1: "Sofa", 2: "Window", 3: "NoSuchType"})
    sofa = CLASSES.index("Sofa")
    assert classes.tolist() == [[0, sofa, sofa, 0], [0, 0, 0, 0]]  # building parts and unknown types: background
    rgb = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3)
    assert downsample_rgb(rgb)[0, 0].tolist() == np.floor(rgb[:2, :2].reshape(-1, 3).mean(0) + 0.5).tolist()


def test_training_is_seeded_and_resuming_reaches_the_same_weights(dataset, tmp_path):
    whole, split = tmp_path / "whole.pt", tmp_path / "split.pt"
    train(dataset, whole, epochs=2, seed=3, batch_size=2, validation=[], arch=TINY)
    train(dataset, split, epochs=2, seed=3, batch_size=2, validation=[], arch=TINY, max_steps=3)
    assert split.with_name("split.pt.ckpt").is_file()
    record = train(dataset, split, epochs=2, seed=3, batch_size=2, validation=[], arch=TINY, resume=True)
    assert record["steps"] == 4 and len(record["history"]) == 2
    a, b = (torch.load(p, weights_only=True)["state_dict"] for p in (whole, split))
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="made with other arguments"):
        train(dataset, split, epochs=3, seed=3, batch_size=2, validation=[], arch=TINY, resume=True)


def test_folding_batchnorm_keeps_the_function():
    torch.manual_seed(0)
    net = SegmentationNet(TINY)
    for module in net.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-1, 1)
            module.running_var.uniform_(0.5, 2)
            module.weight.data.uniform_(0.5, 2)
    x = torch.randn(2, 5, 24, 32)
    with torch.inference_mode():
        expected = net.eval()(x)
        assert torch.allclose(fold_batchnorm(net)(x), expected, atol=1e-5)


def test_components_split_at_depth_steps_and_score_their_mean_confidence():
    classes = np.zeros((6, 10), dtype=np.int64)
    classes[1:5, 1:9] = 7  # one blob of one class ...
    depth = np.full((6, 10), 2.0, dtype=np.float32)
    depth[:, 5:] = 3.0  # ... whose right half lies a metre behind
    confidence = np.where(classes > 0, 0.9, 0.2).astype(np.float32)
    confidence[1:5, 1:5] = 0.7
    labels, kinds, scores = extract(classes, confidence, depth, InstanceConfig(min_area=4))
    assert kinds == [7, 7] and len(np.unique(labels)) == 3
    assert sorted(round(s, 3) for s in scores) == [0.7, 0.9]
    assert labels[1, 1] != labels[1, 8] and labels[1, 5] > 0  # the step's rim joins one of them
    flat = np.full((6, 10), 2.0, dtype=np.float32)
    assert extract(classes, confidence, flat, InstanceConfig(min_area=4))[1] == [7]
    assert extract(classes, confidence, flat, InstanceConfig(min_area=33))[1] == []
    assert extract(classes, confidence, flat, InstanceConfig(min_score=0.85))[1] == []


def test_the_detector_never_reads_the_instance_layer(weights, views):
    detector = build_detector(PerceptionConfig(detector="learned", learned=LearnedConfig(weights=str(weights),
                                                                                          min_score=0.0)))
    assert isinstance(detector, LearnedDetector)
    found, masks = detector.detect_with_masks(views)
    blank = views.model_copy(update={"views": [v.model_copy(update={"instances": None, "instance_labels": {}})
                                               for v in views.views]})
    assert detector.detect(blank) == found
    assert found.detector.startswith("learned:") and len(found.views) == 8
    assert sum(len(v.detections) for v in found.views) > 0, "min_score 0 keeps every component"
    for view, view_masks in zip(found.views, masks):
        assert len(view_masks) == len(view.detections)
        scores = [d.score for d in view.detections]
        assert scores == sorted(scores, reverse=True)
        for d, mask in zip(view.detections, view_masks):
            rows, cols = np.nonzero(mask)
            assert d.pixel_area == mask.sum() and d.box == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
            assert d.label in LABELS.values()


def test_the_shipped_weights_load_and_detect(views):
    path = shipped_weights()
    assert path.is_file() and path.stat().st_size <= 20 * 2**20
    net, record = load_network(path)
    assert record["seed"] == 0 and record["dataset_views"] > 1000
    assert (path.parent / "MODEL_CARD.md").is_file()
    detector = build_detector(PerceptionConfig(detector="learned"))
    assert detector.detect(views) == detector.detect(views)


def test_a_weights_file_of_another_kind_is_refused(tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"something": 1}, bad)
    with pytest.raises(ValueError, match="not a weights file"):
        load_network(bad)
    with pytest.raises(ValueError, match="no weights file"):
        load_network(tmp_path / "missing.pt")


def test_average_precision():
    assert average_precision([], 0) is None and average_precision([], 3) == 0.0
    assert average_precision([(0.9, True), (0.8, True)], 2) == 1.0
    # a false positive ranked first: precision 2/3 at full recall, interpolated back to recall 0
    assert average_precision([(0.9, False), (0.8, True), (0.7, True)], 2) == pytest.approx(2 / 3, abs=1e-4)
    assert average_precision([(0.9, True), (0.8, False)], 2) == pytest.approx(51 / 101, abs=1e-4)


def test_the_dataset_reader_refuses_another_vocabulary(dataset, tmp_path):
    manifest = json.loads((dataset / "manifest.json").read_text())
    manifest["classes"] = manifest["classes"][:-1]
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="class list"):
        Dataset(tmp_path)


def test_target_views_show_the_targets_they_aim_at(tmp_path):
    manifest = perception_dataset.build([HOUSE], views_per_house=0, seed=0, out=tmp_path, target_views=3)
    assert manifest["views"] == 3 and manifest["target_views_per_house"] == 3
    with np.load(tmp_path / manifest["houses"][0]["file"]) as shard:
        classes = shard["classes"]
    targets = [CLASSES.index(t) for t in TARGET_TYPES]
    # each view holds a target, most of the 100 pixels asked for (at 320x240: a quarter here)
    assert all(np.isin(view, targets).sum() >= 10 for view in classes)


def test_target_poses_stay_in_range_and_face_the_target():
    class Obj:
        def __init__(self, kind, x, z):
            self.object_type, self.position, self.instance_id = kind, (x, 0.5, z), 7

    cells = np.array([[0.0, 0.0], [2.0, 0.0], [10.0, 0.0]])
    poses = perception_dataset.target_poses([Obj("Bed", 0.0, 0.0), Obj("Vase", 2.0, 0.0)], cells, 5,
                                            np.random.default_rng(0))
    # only the bed is a target; only the cell 2 m away is 0.8-3 m from it; it lies at -x: heading 270
    assert len(poses) == 5 and all(i == 7 and (p.x, p.z) == (2.0, 0.0) for p, i in poses)
    assert all(abs(angle_diff_deg(p.yaw_deg, 270.0)) <= perception_dataset.TARGET_JITTER_DEG for p, _ in poses)
    assert perception_dataset.target_poses([Obj("Vase", 0.0, 0.0)], cells, 3, np.random.default_rng(0)) == []


def test_training_pools_datasets_and_starts_from_given_weights(dataset, weights, tmp_path):
    out = tmp_path / "b.pt"
    record = train([dataset, dataset], out, epochs=1, seed=0, batch_size=2, validation=[], init=weights,
                   max_steps=0)
    assert record["dataset_views"] == 8 and record["train_views"] == 8 and record["init"]["file"] == str(weights)
    start, _ = load_network(out)
    given, _ = load_network(weights)
    for a, b in zip(start.state_dict().values(), given.state_dict().values()):
        assert torch.equal(a, b)  # no step taken: the given network, its (tiny) architecture too
    with pytest.raises(ValueError, match="vocabulary"):
        bad = tmp_path / "bad.pt"
        torch.save({"classes": ["background"]}, bad)
        train(dataset, tmp_path / "c.pt", epochs=1, seed=0, validation=[], init=bad)


def test_the_context_branch_extends_a_trained_network_as_a_no_op_then_learns(dataset, weights, tmp_path):
    given, _ = load_network(weights)
    wider = dataclasses.replace(TINY, context=True)
    out = tmp_path / "ctx.pt"
    train(dataset, out, epochs=1, seed=0, batch_size=2, validation=[], init=weights, arch=wider, max_steps=0)
    extended, _ = load_network(out)
    x = torch.randn(2, 5, 120, 160)
    with torch.inference_mode():
        assert torch.equal(given(x), extended(x))
    train(dataset, tmp_path / "ctx2.pt", epochs=1, seed=0, batch_size=2, validation=[], init=weights, arch=wider)
    state = torch.load(tmp_path / "ctx2.pt", weights_only=True)
    assert state["architecture"]["context"] and state["state_dict"]["context.weight"].abs().sum() > 0
    with pytest.raises(ValueError, match="cannot start"):
        train(dataset, tmp_path / "x.pt", epochs=1, seed=0, validation=[], init=weights, arch=Architecture())


def test_the_width_is_a_field_of_the_weights_file_and_loading_checks_it(dataset, weights, tmp_path, capsys):
    from lgr_perception.learned import cli

    out = tmp_path / "w.pt"
    assert cli.main(["--data", str(dataset), "--out", str(out), "--epochs", "1", "--batch", "2",
                     "--validation", "--widths", "6", "8", "10", "12", "--decoder-width", "5",
                     "--max-steps", "1"]) == 0
    state = torch.load(out, weights_only=True)
    assert state["architecture"]["widths"] == (6, 8, 10, 12) and state["architecture"]["decoder_width"] == 5
    net, _ = load_network(out)
    assert net.arch.widths == (6, 8, 10, 12)
    # a record that does not fit its tensors is refused, by name
    state["architecture"]["widths"] = [6, 8, 10, 14]
    torch.save(state, tmp_path / "lying.pt")
    with pytest.raises(ValueError, match="do not fit its architecture record"):
        load_network(tmp_path / "lying.pt")
    state["architecture"]["widths"] = [6, 8, 10]
    torch.save(state, tmp_path / "three.pt")
    with pytest.raises(ValueError, match="4 channel counts"):
        load_network(tmp_path / "three.pt")
    # --init keeps its network's widths: asking for others is an error, not a silent resize
    assert cli.main(["--data", str(dataset), "--out", str(tmp_path / "x.pt"), "--init", str(weights),
                     "--widths", "6", "8", "10", "12", "--max-steps", "0"]) == 1
    assert "cannot change them" in capsys.readouterr().err
