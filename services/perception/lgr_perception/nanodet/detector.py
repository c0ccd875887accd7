"""The `nanodet` detector: NanoDet (COCO-pretrained, `weights/MODEL_CARD.md`) on onnxruntime.

    detector = build_detector(PerceptionConfig(detector="nanodet"))       # the shipped weights
    detections = detector.detect(views)

It reads each view's RGB, and its depth only to place the boxes in the world (as `semantic` and
`learned` do); never `instances` or `instance_labels`, so a real robot's camera is detected as it
is. The 8 views go through the network as one batch: each RGB image is resized by
`INPUT_SCALE` (bilinear; 320x240 -> 416x312, NanoDet's training scale), normalised as NanoDet's
training was (BGR, mean and std of `MEAN_BGR`, `STD_BGR`) and padded at the bottom and right to
multiples of 32 (416x320). The heads are decoded with `decode.decode` (GFL, per-class
NMS) for the COCO classes that have a ProcTHOR type (`decode.COCO_TYPES`), boxes are brought back to
the camera's pixels and clipped, and boxes under the noise model's `min_pixel_area` are dropped.

Localisation: a box is no mask, so the world position is taken from the depth of the box's central
half (the middle 50 % of its width and height: the object, not the wall beside a chair's legs),
reduced to the band around its median depth and back-projected (`localisation.localise`, the same
code as every other detector's). `pixel_area` is the box's area.

The weights, the number of onnxruntime threads and the lowest score come from the `learned` fields
of the config (`LGR_PERCEPTION_WEIGHTS`, `LGR_PERCEPTION_THREADS`, `LGR_PERCEPTION_MIN_SCORE`).
A weights file that onnxruntime cannot load, or whose inputs and outputs are not NanoDet's, is a
ValueError when the detector is built (so the service stops at start-up, naming the file).
"""

from __future__ import annotations

import hashlib
import logging
from importlib import resources
from pathlib import Path

import numpy as np
from lgr_common import imaging
from lgr_common.errors import ContractError
from lgr_common.messages import Detection, DetectionsMessage, View, ViewDetections, ViewsMessage
from lgr_common.vocabulary import label_of
from PIL import Image

from lgr_perception.config import PerceptionConfig
from lgr_perception.learned.inputs import SCALE, downsample_rgb
from lgr_perception.localisation import localise
from lgr_perception.nanodet.decode import BINS, COCO_TYPES, NUM_CLASSES, STRIDES, Decoded, decode

log = logging.getLogger(__name__)

INPUTS = ("image",)
OUTPUTS = tuple(f"{head}_{s}" for s in STRIDES for head in ("cls", "reg"))
INPUT_SCALE = 1.3
"""320x240 camera pixels -> 416x312 network pixels: objects at the scale NanoDet was trained at
(416x416 letterboxed COCO images)."""
CAMERA_SCALE_KEY = "lgr.camera_scale"
CAMERA_DOWNSAMPLE_KEY = "lgr.camera_downsample"
"""ONNX metadata a fine-tuned file carries: network pixels per camera pixel, and the block average
applied first. They override the detector class's defaults, so weights tuned at another scale
are run at theirs."""
ALIGN = 32
MEAN_BGR = np.array([103.53, 116.28, 123.675], dtype=np.float32)[:, None, None]
STD_BGR = np.array([57.375, 57.12, 58.395], dtype=np.float32)[:, None, None]
"""NanoDet's input normalisation (its configs' `img_norm_cfg`, on BGR images as cv2 reads them)."""
NMS_IOU = 0.6
MAX_PER_VIEW = 100
LOCALISATION_SAMPLES = 400
"""About this many depth pixels per box (a median and a mean need no more)."""


def shipped_weights(name: str = "nanodet.onnx") -> Path:
    return Path(str(resources.files("lgr_perception") / "nanodet" / "weights" / name))


def load_session(path: Path, threads: int = 1):
    """An onnxruntime session on NanoDet's graph; raises ValueError naming the file otherwise."""
    import onnxruntime

    if not path.is_file():
        raise ValueError(f"nanodet: no weights file at {path}")
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = 3
    try:
        session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types for a file it cannot read
        raise ValueError(f"nanodet: {path} is not an ONNX model onnxruntime can load ({exc})") from exc
    inputs = tuple(i.name for i in session.get_inputs())
    outputs = {o.name: o.shape for o in session.get_outputs()}
    if inputs != INPUTS or set(outputs) != set(OUTPUTS):
        raise ValueError(f"nanodet: {path} has inputs {list(inputs)} and outputs {sorted(outputs)}, "
                         f"not NanoDet's {list(INPUTS)} and {sorted(OUTPUTS)}")
    widths = {name: shape[-1] for name, shape in outputs.items()}
    if any(widths[f"cls_{s}"] != NUM_CLASSES or widths[f"reg_{s}"] != 4 * BINS for s in STRIDES):
        raise ValueError(f"nanodet: {path} gives {widths}, not {NUM_CLASSES} class scores and "
                         f"{4 * BINS} side bins per stride")
    return session


def network_input(images: list[np.ndarray], scale: float = INPUT_SCALE, align: int = ALIGN) -> np.ndarray:
    """(B, 3, H, W) float32 network input of uint8 (h, w, 3) RGB images of one size: resized by
    `scale` (bilinear), normalised as NanoDet's training was (BGR, `MEAN_BGR`, `STD_BGR`), and
    padded at the bottom and right to multiples of `align` with zeros (the normalised mean colour)."""
    h, w = images[0].shape[:2]
    sh, sw = round(h * scale), round(w * scale)
    batch = np.zeros((len(images), 3, -(-sh // align) * align, -(-sw // align) * align), dtype=np.float32)
    for k, rgb in enumerate(images):
        if rgb.shape[:2] != (h, w):
            raise ContractError(f"view {k}: RGB {rgb.shape[:2]} is not the size of view 0's {(h, w)}")
        resized = rgb if (sh, sw) == (h, w) else np.asarray(Image.fromarray(rgb).resize((sw, sh), Image.BILINEAR))
        batch[k, :, :sh, :sw] = (resized[:, :, ::-1].transpose(2, 0, 1) - MEAN_BGR) / STD_BGR
    return batch


def camera_boxes(decoded: Decoded, scale: float, image_size: tuple[int, int]) -> np.ndarray:
    """(K, 4) integer boxes x0, y0, x1, y1 (x1, y1 exclusive) in camera pixels, clipped to the image."""
    height, width = image_size
    boxes = decoded.boxes / scale
    out = np.empty((len(boxes), 4), dtype=np.int64)
    out[:, 0] = np.clip(np.floor(boxes[:, 0]), 0, width)
    out[:, 1] = np.clip(np.floor(boxes[:, 1]), 0, height)
    out[:, 2] = np.clip(np.ceil(boxes[:, 2]), 0, width)
    out[:, 3] = np.clip(np.ceil(boxes[:, 3]), 0, height)
    out[:, 2] = np.maximum(out[:, 2], out[:, 0])
    out[:, 3] = np.maximum(out[:, 3], out[:, 1])
    return out


class NanoDetDetector:
    """NanoDet on RGB (`weights/MODEL_CARD.md`); `name` and the weights file are the factory's."""

    name = "nanodet"
    weights_file = "nanodet.onnx"
    downsample = 1
    """The RGB is first averaged over blocks of this side (2: the 160x120 of the perception
    datasets, what the fine-tuned weights were trained on); the network input stays 1.3x the camera's."""

    def __init__(self, config: PerceptionConfig) -> None:
        self.config = config
        learned = config.learned
        path = Path(learned.weights) if learned.weights else shipped_weights(self.weights_file)
        self.session = load_session(path, learned.threads)
        self.weights_id = hashlib.sha256(path.read_bytes()).hexdigest()[:8]
        self.min_score = learned.min_score
        self.scale = INPUT_SCALE
        metadata = self.session.get_modelmeta().custom_metadata_map
        try:
            self.scale = float(metadata.get(CAMERA_SCALE_KEY, self.scale))
            self.downsample = int(metadata.get(CAMERA_DOWNSAMPLE_KEY, self.downsample))
        except ValueError as exc:
            raise ValueError(f"{self.name}: {path} has unreadable input metadata ({exc})") from exc
        if self.downsample not in (1, SCALE):
            raise ValueError(f"{self.name}: downsample must be 1 or {SCALE}")
        log.info("%s detector: weights %s (%s), %d onnxruntime thread(s)", self.name, path, self.weights_id,
                 learned.threads)

    def detect(self, views: ViewsMessage) -> DetectionsMessage:
        """Detections of every view; raises ContractError when a payload cannot be decoded."""
        decoded = [self._decode_view(v) for v in views.views]
        per_view: list[list[Detection]] = []
        if decoded:
            images = [downsample_rgb(rgb) if self.downsample == SCALE else rgb for rgb, _ in decoded]
            batch = network_input(images, self.scale * self.downsample)
            heads = self.session.run(list(OUTPUTS), {INPUTS[0]: batch})
            size = batch.shape[2:]
            for k, (view, (rgb, depth)) in enumerate(zip(views.views, decoded)):
                found = decode([(heads[2 * i][k], heads[2 * i + 1][k]) for i in range(len(STRIDES))], size,
                               self.min_score, NMS_IOU, MAX_PER_VIEW)
                per_view.append(self._detections(view, depth, found))
        return DetectionsMessage(
            robot_id=views.robot_id, episode_id=views.episode_id, viewpoint=views.viewpoint, pose=views.pose,
            detector=f"{self.name}:{self.weights_id}",
            views=[ViewDetections(index=v.index, heading_deg=v.heading_deg, detections=d)
                   for v, d in zip(views.views, per_view)],
        )

    @staticmethod
    def _decode_view(view: View) -> tuple[np.ndarray, np.ndarray]:
        rgb = imaging.decode_rgb(view.rgb)
        depth = imaging.decode_depth(view.depth)
        if rgb.shape[:2] != depth.shape:
            raise ContractError(f"view {view.index}: RGB {rgb.shape[:2]} and depth {depth.shape} do not match")
        return rgb, depth

    def _detections(self, view: View, depth: np.ndarray, found: Decoded) -> list[Detection]:
        boxes = camera_boxes(found, self.scale, depth.shape)
        areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
        keep = np.nonzero(areas >= self.config.noise.min_pixel_area)[0]
        if not len(keep):
            return []
        regions, all_rows, all_cols = [], [], []
        for i, k in enumerate(keep):
            x0, y0, x1, y1 = boxes[k]
            # the central half of the box, sampled so that it gives about LOCALISATION_SAMPLES pixels
            cx0, cx1 = x0 + (x1 - x0) // 4, x1 - (x1 - x0) // 4
            cy0, cy1 = y0 + (y1 - y0) // 4, y1 - (y1 - y0) // 4
            step = max(1, int(np.sqrt(max(1, (cx1 - cx0) * (cy1 - cy0)) / LOCALISATION_SAMPLES)))
            patch = depth[cy0:cy1:step, cx0:cx1:step]
            rows, cols = np.nonzero(np.isfinite(patch))
            regions.append(np.full(len(rows), i))
            all_rows.append(rows * step + cy0)
            all_cols.append(cols * step + cx0)
        camera_to_world = np.asarray(view.camera_to_world, dtype=np.float64).reshape(4, 4)
        located = localise(np.concatenate(regions), np.concatenate(all_rows), np.concatenate(all_cols), len(keep),
                           depth, view.intrinsics, camera_to_world, self.config.localisation)
        out = []
        for i, k in enumerate(keep):
            position = located.positions[i]
            placed = bool(np.isfinite(position[0]))
            out.append(Detection(
                label=label_of(COCO_TYPES[int(found.classes[k])]), score=round(float(found.scores[k]), 6),
                box=tuple(int(v) for v in boxes[k]), pixel_area=int(areas[k]),
                position=tuple(float(v) for v in position) if placed else None,
                range_m=float(located.ranges[i]) if placed else None,
            ))
        out.sort(key=lambda d: (-d.score, -d.pixel_area, d.label))
        return out


class NanoDetTunedDetector(NanoDetDetector):
    """NanoDet fine-tuned on our renders (`weights/MODEL_CARD-tuned.md`)."""

    name = "nanodet-tuned"
    weights_file = "nanodet-tuned.onnx"
    downsample = SCALE


class NanoDetFastDetector(NanoDetTunedDetector):
    """NanoDet fine-tuned further at a smaller input (256x192: its file records 0.8 network pixels
    per camera pixel), 2.4x cheaper (`weights/MODEL_CARD-tuned.md`, run 3)."""

    name = "nanodet-fast"
    weights_file = "nanodet-fast.onnx"


def pretrained(config: PerceptionConfig) -> NanoDetDetector:
    """The best pretrained detector shipped (the `pretrained` entry point): `nanodet-fast` (the one
    within the 150 ms budget, lgr-fused's SPL within 10 % of `semantic`'s; README), else
    `nanodet-tuned`, else the zero-shot `nanodet`."""
    for kind in (NanoDetFastDetector, NanoDetTunedDetector):
        if shipped_weights(kind.weights_file).is_file():
            return kind(config)
    return NanoDetDetector(config)
