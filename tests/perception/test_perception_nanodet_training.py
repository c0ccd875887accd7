"""NanoDet in torch: the module agrees with onnxruntime on rendered views, tuned weights are written
back into the graph, ATSS assignment and boxes from masks, and a seconds-long fine-tune whose
output the `nanodet-tuned` detector loads (the machinery, not the quality)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from lgr_common import imaging
from lgr_eval.studies import perception_dataset
from lgr_perception import LearnedConfig, PerceptionConfig
from lgr_perception.learned.inputs import CLASS_INDEX
from lgr_perception.nanodet.detector import OUTPUTS, NanoDetTunedDetector, load_session, network_input, shipped_weights
from lgr_perception.nanodet.model import ONNX_CONVS, NanoDetG, load_onnx_weights, write_onnx
from lgr_perception.nanodet.training import anchor_points, atss_assign, gfl_loss, train, view_boxes

from tests.conftest import HOUSES
from tests.perception.rendered_views import rendered_views

pytest.importorskip("onnx", reason="the perception [train] extra")
HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"  # a tuning house


@pytest.fixture(scope="module")
def images():
    views = rendered_views(HOUSE, "nanodet-torch-test", 3, "nanodet")
    return network_input([imaging.decode_rgb(v.rgb) for v in views.views[:3]])


@pytest.fixture(scope="module")
def model():
    return load_onnx_weights(NanoDetG().eval(), shipped_weights())


def _run(session, x):
    return session.run(list(OUTPUTS), {"image": x})


def test_the_torch_module_computes_what_the_onnx_graph_does(model, images):
    assert len(ONNX_CONVS) == 34  # every Conv of the converted graph
    expected = _run(load_session(shipped_weights()), images)
    with torch.no_grad():
        got = [t.numpy() for pair in model(torch.from_numpy(images)) for t in pair]
    for name, e, g in zip(OUTPUTS, expected, got):
        assert e.shape == g.shape, name
        assert np.abs(e - g).max() < (1e-4 if name.startswith("cls") else 1e-3), name


def test_tuned_weights_are_written_back_into_the_graph(model, images, tmp_path):
    changed = load_onnx_weights(NanoDetG().eval(), shipped_weights())
    with torch.no_grad():
        changed.head_outs[0].conv.bias[56] += 3.0  # the chair logit at stride 8
    out = tmp_path / "changed.onnx"
    write_onnx(changed, shipped_weights(), out, {"tuned": "test"})
    ort = _run(load_session(out), images)
    with torch.no_grad():
        torch_heads = [t.numpy() for pair in changed(torch.from_numpy(images)) for t in pair]
    assert np.abs(ort[0] - torch_heads[0]).max() < 1e-4
    original = _run(load_session(shipped_weights()), images)
    assert (ort[0][..., 56] > original[0][..., 56]).all() and np.allclose(ort[2], original[2], atol=1e-6)
    assert torch.equal(load_onnx_weights(NanoDetG(), out).head_outs[0].conv.bias, changed.head_outs[0].conv.bias)


def test_atss_assigns_the_cells_near_a_box_centre_on_its_scale():
    centres, strides, slices = anchor_points((64, 96))
    box = torch.tensor([[30.0, 10.0, 62.0, 50.0]])  # 32 x 40 px: stride 8 anchors (40 px) fit it best
    assigned = atss_assign(centres, strides, slices, box)
    positive = torch.nonzero(assigned == 0).flatten()
    assert len(positive) > 0
    c = centres[positive]
    assert ((c[:, 0] > 30) & (c[:, 0] < 62) & (c[:, 1] > 10) & (c[:, 1] < 50)).all()
    assert (strides[positive] == 8).all()
    assert (atss_assign(centres, strides, slices, torch.zeros((0, 4))) == -1).all()


def test_boxes_come_from_the_masks_of_mapped_types():
    ids = np.zeros((20, 30), np.uint16)
    classes = np.zeros((20, 30), np.uint8)
    ids[2:8, 3:10], classes[2:8, 3:10] = 1, CLASS_INDEX["Chair"]
    ids[10:19, 0:25], classes[10:19, 0:25] = 2, CLASS_INDEX["Bed"]
    ids[0:2, 20:22], classes[0:2, 20:22] = 3, CLASS_INDEX["Chair"]  # 4 px: too small
    ids[12:18, 26:30], classes[12:18, 26:30] = 4, CLASS_INDEX["Pillow"]  # no COCO class
    boxes, labels = view_boxes(ids, classes, min_pixels=12)
    assert boxes.tolist() == [[3, 2, 10, 8], [0, 10, 25, 19]] and labels.tolist() == [56, 59]


def test_the_loss_is_finite_and_reaches_the_heads(model, images):
    boxes = torch.tensor([[100.0, 80.0, 220.0, 260.0]])
    targets = [(boxes, torch.tensor([59]))] + [(torch.zeros((0, 4)), torch.zeros(0, dtype=torch.long))] * 2
    heads = model(torch.from_numpy(images), logits=True)
    loss, stats = gfl_loss(heads, targets, tuple(images.shape[2:]))
    assert torch.isfinite(loss) and stats["positives"] > 0
    loss.backward()
    assert model.head_outs[0].conv.weight.grad is not None
    model.zero_grad(set_to_none=True)


@pytest.mark.slow
def test_a_short_fine_tune_writes_weights_the_tuned_detector_loads(tmp_path):
    data = tmp_path / "data"
    perception_dataset.build([HOUSE], views_per_house=4, seed=0, out=data)
    out = tmp_path / "tuned.onnx"
    record = train([data], out, epochs=1, minutes=5, seed=0, batch_size=2)
    assert record["steps"] == 2 and out.is_file() and out.with_suffix(".onnx.pt").is_file()
    assert json.loads(out.with_suffix(".onnx.json").read_text())["training_views"] == 4
    detector = NanoDetTunedDetector(PerceptionConfig(detector="nanodet-tuned", learned=LearnedConfig(weights=str(out))))
    assert detector.downsample == 2
    assert detector.weights_id == hashlib.sha256(out.read_bytes()).hexdigest()[:8]
    again = tmp_path / "again.onnx"
    train([data], again, epochs=1, minutes=5, seed=0, batch_size=2)
    assert again.read_bytes() == out.read_bytes()  # seeded: the same weights
    assert detector.scale == pytest.approx(1.3)
    smaller = tmp_path / "smaller.onnx"
    train([data], smaller, epochs=1, minutes=5, seed=0, batch_size=2, input_scale=1.6)
    follows = NanoDetTunedDetector(PerceptionConfig(detector="nanodet-tuned", learned=LearnedConfig(weights=str(smaller))))
    assert follows.scale == pytest.approx(0.8) and follows.downsample == 2  # the file's own input geometry
