"""The `learned` detector: a network that looks at the pixels (RGB and depth) of the 8 views.

    detector = build_detector(PerceptionConfig(detector="learned"))   # the shipped weights
    detections = detector.detect(views)

It reads each view's RGB and depth, never `instances` or `instance_labels` (a view with a blank
instance layer gives the same detections). The 8 views go through the network as one batch
(`torch.inference_mode`, at most `LearnedConfig.threads` torch threads); per view the per-pixel
classes become instances (`instances.extract`: connected components split at depth steps, score
= mean class probability) at the network's output resolution (80x60), their masks are brought
back to the camera's (each cell 4x4 pixels), and areas,
boxes and world positions come from the same code as the `semantic` detector's
(`segmentation.segment`, `localisation`). Deterministic: no sampling anywhere.
"""

from __future__ import annotations

import hashlib
import json
import logging
from importlib import resources
from pathlib import Path

import numpy as np
import torch
from lgr_common import imaging
from lgr_common.errors import ContractError
from lgr_common.messages import Detection, DetectionsMessage, View, ViewDetections, ViewsMessage
from lgr_common.vocabulary import label_of

from lgr_perception.config import PerceptionConfig
from lgr_perception.confusion import DETECTABLE_TYPES
from lgr_perception.learned.inputs import CLASSES, SCALE, downsample_nearest, downsample_rgb, network_input
from lgr_perception.learned.instances import InstanceConfig, extract, extract_objects
from lgr_perception.learned.model import OUTPUT_STRIDE, Architecture, SegmentationNet, fold_batchnorm
from lgr_perception.localisation import instance_pixels, localise
from lgr_perception.segmentation import segment

log = logging.getLogger(__name__)
_DETECTABLE = frozenset(DETECTABLE_TYPES)
WEIGHTS_NAME = "learned.pt"
STRIDE = SCALE * OUTPUT_STRIDE
"""Camera pixels per side of one output cell of the network (4: 320x240 -> 80x60)."""


def shipped_weights() -> Path:
    return Path(str(resources.files("lgr_perception") / "learned" / "weights" / WEIGHTS_NAME))


def load_network(path: Path) -> tuple[SegmentationNet, dict]:
    """The network of a weights file of `lgr perception train` (BatchNorm folded, eval mode) and
    its training record; raises ValueError for a file that is not one, or of another vocabulary."""
    if not path.is_file():
        raise ValueError(f"no weights file at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        if list(state["classes"]) != list(CLASSES):
            raise ValueError(f"{path}: weights trained on another class list")
        try:
            arch = Architecture.from_dict(state["architecture"])
        except ValueError as exc:
            raise ValueError(f"{path}: its architecture record is not one: {exc}") from exc
        net = SegmentationNet(arch)
        shapes = {k: tuple(v.shape) for k, v in net.state_dict().items()}
        stored = {k: tuple(v.shape) for k, v in state["state_dict"].items()}
        if shapes != stored:  # the architecture record (widths, decoder width, context) must fit the tensors
            wrong = sorted(k for k in set(shapes) | set(stored) if shapes.get(k) != stored.get(k))
            raise ValueError(f"{path}: its tensors do not fit its architecture record {arch} ({wrong[:3]} ...)")
        net.load_state_dict(state["state_dict"])
    except (KeyError, RuntimeError, TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: not a weights file of `lgr perception train` ({exc})") from exc
    return fold_batchnorm(net.eval()), json.loads(state.get("training", "{}"))


class LearnedDetector:
    name = "learned"

    def __init__(self, config: PerceptionConfig) -> None:
        self.config = config
        learned = config.learned
        path = Path(learned.weights) if learned.weights else shipped_weights()
        self.network, self.training = load_network(path)
        self.weights_id = hashlib.sha256(path.read_bytes()).hexdigest()[:8]
        self.instance_config = InstanceConfig(min_score=learned.min_score, grouping=learned.grouping,
                                              min_area=max(1, config.noise.min_pixel_area // STRIDE**2))
        self.threads = learned.threads
        if torch.get_num_threads() > self.threads:
            torch.set_num_threads(self.threads)  # process-wide: torch has no per-call thread count
        log.info("learned detector: weights %s (%s)", path, self.weights_id)

    def detect(self, views: ViewsMessage) -> DetectionsMessage:
        """Detections of every view; raises ContractError when a payload cannot be decoded."""
        return self.detect_with_masks(views)[0]

    def detect_with_masks(self, views: ViewsMessage) -> tuple[DetectionsMessage, list[list[np.ndarray]]]:
        """The detections and, per view, the (H, W) boolean mask of each detection, in order."""
        decoded = [self._decode(v) for v in views.views]
        per_view: list[list[Detection]] = []
        masks: list[list[np.ndarray]] = []
        if decoded:
            classes, confidence = self._classify(decoded)
            for view, (_, depth), c, p in zip(views.views, decoded, classes, confidence):
                found, found_masks = self._instances(view, depth, c, p)
                per_view.append(found)
                masks.append(found_masks)
        message = DetectionsMessage(
            robot_id=views.robot_id, episode_id=views.episode_id, viewpoint=views.viewpoint, pose=views.pose,
            detector=f"{self.name}:{self.weights_id}",
            views=[ViewDetections(index=v.index, heading_deg=v.heading_deg, detections=d)
                   for v, d in zip(views.views, per_view)],
        )
        return message, masks

    @staticmethod
    def _decode(view: View) -> tuple[np.ndarray, np.ndarray]:
        rgb = imaging.decode_rgb(view.rgb)
        depth = imaging.decode_depth(view.depth)
        if rgb.shape[:2] != depth.shape or rgb.shape[0] % STRIDE or rgb.shape[1] % STRIDE:
            raise ContractError(f"view {view.index}: RGB {rgb.shape[:2]} and depth {depth.shape} do not match "
                                f"or are not divisible by {STRIDE}")
        return rgb, depth

    def _classify(self, decoded: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
        """Arg-max class and its probability per pixel at the network's resolution, all views at once."""
        rgb = np.stack([downsample_rgb(r) for r, _ in decoded])
        depth = np.stack([downsample_nearest(d) for _, d in decoded])
        with torch.inference_mode():
            logits = self.network(torch.from_numpy(network_input(rgb, depth)))
            if self.instance_config.grouping == "objects":
                probabilities = torch.softmax(logits, dim=1).numpy()
                return probabilities, probabilities
            top, classes = logits.max(dim=1)
            confidence = torch.exp(top - torch.logsumexp(logits, dim=1))
        return classes.numpy().astype(np.int64), confidence.numpy()

    def _instances(self, view: View, depth: np.ndarray, classes: np.ndarray, confidence: np.ndarray
                   ) -> tuple[list[Detection], list[np.ndarray]]:
        if self.instance_config.grouping == "objects":
            small, kinds, scores = extract_objects(classes, depth[::STRIDE, ::STRIDE], self.instance_config)
        else:
            small, kinds, scores = extract(classes, confidence, depth[::STRIDE, ::STRIDE], self.instance_config)
        if not kinds:
            return [], []
        ids = np.repeat(np.repeat(small, STRIDE, axis=0), STRIDE, axis=1).astype(np.uint16)
        labels = {k + 1: CLASSES[c] for k, c in enumerate(kinds)}
        instances = segment(ids, labels, _DETECTABLE, self.config.noise.min_pixel_area)
        config = self.config.localisation
        camera_to_world = np.asarray(view.camera_to_world, dtype=np.float64).reshape(4, 4)
        region, rows, cols = instance_pixels(ids, depth, instances, config)
        located = localise(region, rows, cols, len(instances), depth, view.intrinsics, camera_to_world, config)
        out = []
        for i, instance_id in enumerate(instances.ids):
            position = located.positions[i]
            found = bool(np.isfinite(position[0]))
            detection = Detection(
                label=label_of(instances.types[i]), score=round(scores[int(instance_id) - 1], 6),
                box=tuple(int(v) for v in instances.boxes[i]), pixel_area=int(instances.area[i]),
                position=tuple(float(v) for v in position) if found else None,
                range_m=float(located.ranges[i]) if found else None,
            )
            out.append((detection, ids == instance_id))
        out.sort(key=lambda dm: (-dm[0].score, -dm[0].pixel_area, dm[0].label))
        return [d for d, _ in out], [m for _, m in out]
