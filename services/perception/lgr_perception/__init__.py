"""LGR perception service: detectors, views in, detections out.

    from lgr_perception import PerceptionConfig, build_detector
    detector = build_detector(PerceptionConfig(seed=0))     # the `semantic` detector, default noise
    detections = detector.detect(views)                       # ViewsMessage -> DetectionsMessage
"""

__version__ = "0.1.0"

from lgr_perception.config import NOISE_PRESETS, LearnedConfig, LocalisationConfig, NoiseModel, PerceptionConfig, noise_preset
from lgr_perception.detector import Detector, available_detectors, build_detector
from lgr_perception.semantic import SemanticDetector

__all__ = [
    "NOISE_PRESETS",
    "Detector",
    "LearnedConfig",
    "LocalisationConfig",
    "NoiseModel",
    "PerceptionConfig",
    "SemanticDetector",
    "available_detectors",
    "build_detector",
    "noise_preset",
]
