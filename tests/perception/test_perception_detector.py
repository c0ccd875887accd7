"""The Detector protocol, detectors chosen by name, and what `detect` keeps of the views."""

from __future__ import annotations

import pytest
from lgr_common.errors import ContractError
from lgr_common.messages import DetectionsMessage, EncodedImage
from lgr_perception import (
    Detector,
    PerceptionConfig,
    SemanticDetector,
    available_detectors,
    build_detector,
    noise_preset,
)
from lgr_perception import detector as registry

from tests.perception.perception_scenes import Box, views_message

SCENE = [Box.at(1, "Chair", 0.3, 2.0, (0.5, 0.9, 0.5)), Box.at(2, "Toilet", 2.0, 0.4, (0.4, 0.8, 0.6))]


def test_semantic_is_the_default_detector():
    detector = build_detector(PerceptionConfig())
    assert isinstance(detector, SemanticDetector) and isinstance(detector, Detector)
    assert "semantic" in available_detectors()


def test_an_unknown_detector_is_a_precise_error():
    with pytest.raises(ValueError, match=r"unknown detector 'maskrcnn'; available: \['learned', 'nanodet', 'nanodet-fast', 'nanodet-tuned', 'pretrained', 'semantic'\]"):
        build_detector(PerceptionConfig(detector="maskrcnn"))


class _EntryPoint:
    name = "echo"

    def load(self):
        return EchoDetector


class EchoDetector:
    """A plugin detector: reports nothing, the way an RGB model on black images would."""

    name = "echo"

    def __init__(self, config: PerceptionConfig) -> None:
        self.config = config

    def detect(self, views) -> DetectionsMessage:
        return DetectionsMessage(robot_id=views.robot_id, episode_id=views.episode_id, viewpoint=views.viewpoint,
                                 pose=views.pose, detector=self.name,
                                 views=[{"index": v.index, "heading_deg": v.heading_deg} for v in views.views])


def test_plugins_come_from_the_entry_point_group(monkeypatch):
    monkeypatch.setattr(registry, "entry_points", lambda group: [_EntryPoint()] if group == "lgr.detectors" else [])
    detector = build_detector(PerceptionConfig(detector="echo", seed=4))
    assert isinstance(detector, EchoDetector) and detector.config.seed == 4
    assert available_detectors() == ["echo", "semantic"]


def test_a_plugin_that_is_no_detector_is_refused(monkeypatch):
    class NotADetector:
        def __init__(self, config):
            pass

    class Entry(_EntryPoint):
        def load(self):
            return NotADetector

    monkeypatch.setattr(registry, "entry_points", lambda group: [Entry()])
    with pytest.raises(TypeError, match="does not implement Detector"):
        build_detector(PerceptionConfig(detector="echo"))


def test_detections_carry_the_ids_of_the_views_and_one_entry_per_view():
    message = views_message(SCENE, x=0.5, z=-0.2, episode_id="house-a/3", viewpoint=12, robot_id="robot7")
    detections = build_detector(PerceptionConfig()).detect(message)
    assert (detections.robot_id, detections.episode_id, detections.viewpoint) == ("robot7", "house-a/3", 12)
    assert detections.pose == message.pose
    assert detections.detector == "semantic:default"
    assert [(v.index, v.heading_deg) for v in detections.views] == [(v.index, v.heading_deg) for v in message.views]
    for view in detections.views:
        assert [d.score for d in view.detections] == sorted((d.score for d in view.detections), reverse=True)


def test_a_view_without_segmentation_has_no_detections():
    message = views_message(SCENE, headings=(0.0, 90.0))
    bare = message.views[0].model_copy(update={"instances": None, "instance_labels": {}})
    message = message.model_copy(update={"views": [bare, message.views[1]]})
    detections = build_detector(PerceptionConfig(noise=noise_preset("perfect"))).detect(message)
    assert detections.views[0].detections == []
    assert detections.objects(1) == ["toilet"]


@pytest.mark.parametrize("part", ["depth", "instances"])
def test_a_corrupt_payload_is_a_contract_error(part):
    message = views_message(SCENE, headings=(0.0, 45.0))
    good = getattr(message.views[1], part)
    corrupt = EncodedImage(kind=good.kind, format="png", width=good.width, height=good.height,
                           data=good.data[: len(good.data) // 2])
    views = [message.views[0], message.views[1].model_copy(update={part: corrupt})]
    with pytest.raises(ContractError, match=f"corrupt {good.kind}"):
        build_detector(PerceptionConfig()).detect(message.model_copy(update={"views": views}))
