"""NanoDet's heads to boxes: the GFL decode and per-class NMS, pure numpy.

    decoded = decode(heads, image_size=(320, 416), score_threshold=0.5)   # boxes in input pixels

NanoDet (RangiLyu/nanodet, v0.x heads, as the converted NanoDet-g has) predicts at every cell of
the stride-8, 16 and 32 feature maps, row by row:
- class scores (80 COCO classes, already through a sigmoid: GFL's quality focal loss makes the
  score the expected IoU of the box, so there is no separate objectness);
- a distribution over `BINS` = 11 distances (0..10, in units of the stride) for each of the four
  sides left, top, right, bottom (44 numbers: 4 sides x 11 bins, side-major). The distance of a
  side is the expectation of the softmax over its bins, times the stride (GFL's "integral").

A cell's centre is ((col + 0.5) * stride, (row + 0.5) * stride) in input pixels, and its box is
(cx - left, cy - top, cx + right, cy + bottom). Only the COCO classes of `COCO_TYPES` (those with
a counterpart in our vocabulary) are decoded; boxes of one class whose IoU exceeds
`iou_threshold` are suppressed greedily, best score first (NMS per class, as NanoDet's
`multiclass_nms`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

STRIDES: tuple[int, ...] = (8, 16, 32)
BINS = 11
"""Distance bins per side (NanoDet's reg_max = 10)."""
NUM_CLASSES = 80

COCO_CLASSES: tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat", "traffic light",
    "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog", "horse", "sheep", "cow",
    "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella", "handbag", "tie", "suitcase", "frisbee",
    "skis", "snowboard", "sports ball", "kite", "baseball bat", "baseball glove", "skateboard", "surfboard",
    "tennis racket", "bottle", "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple",
    "sandwich", "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch",
    "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard",
    "cell phone", "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase",
    "scissors", "teddy bear", "hair drier", "toothbrush",
)
"""The 80 COCO detection classes in their standard (0-based, contiguous) order."""

COCO_TYPES: Mapping[int, str] = {
    # the six ObjectNav targets
    56: "Chair", 57: "Sofa", 58: "HousePlant", 59: "Bed", 61: "Toilet", 62: "Television",
    # other COCO classes with the same meaning as a ProcTHOR type (what the ranker reads per view)
    39: "Bottle", 41: "Cup", 42: "Fork", 43: "Knife", 44: "Spoon", 45: "Bowl", 47: "Apple",
    60: "DiningTable", 63: "Laptop", 65: "RemoteControl", 67: "CellPhone", 68: "Microwave",
    70: "Toaster", 71: "Sink", 72: "Fridge", 73: "Book", 75: "Vase", 77: "TeddyBear",
}
"""COCO class index -> ProcTHOR object type. The rest of COCO (people, vehicles, animals, food,
things with no ProcTHOR type such as oven or keyboard) is never reported."""


@dataclass(frozen=True)
class Decoded:
    boxes: np.ndarray
    """(K, 4) float x0, y0, x1, y1 in input pixels (not clipped)."""
    scores: np.ndarray
    """(K,) class score, best first."""
    classes: np.ndarray
    """(K,) COCO class index."""

    def __len__(self) -> int:
        return len(self.scores)


def grid_sizes(image_size: tuple[int, int], strides: Sequence[int] = STRIDES) -> list[tuple[int, int]]:
    """(rows, cols) of each stride's feature map for an input of (height, width) pixels."""
    height, width = image_size
    return [(-(-height // s), -(-width // s)) for s in strides]


def distances(reg: np.ndarray) -> np.ndarray:
    """(N, 44) side logits -> (N, 4) expected distance per side, in units of the stride."""
    logits = reg.reshape(len(reg), 4, BINS)
    logits = logits - logits.max(axis=2, keepdims=True)
    p = np.exp(logits)
    p /= p.sum(axis=2, keepdims=True)
    return p @ np.arange(BINS, dtype=p.dtype)


def box_iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one (4,) box with (K, 4) boxes (x0, y0, x1, y1, continuous coordinates)."""
    w = np.clip(np.minimum(box[2], boxes[:, 2]) - np.maximum(box[0], boxes[:, 0]), 0, None)
    h = np.clip(np.minimum(box[3], boxes[:, 3]) - np.maximum(box[1], boxes[:, 1]), 0, None)
    inter = w * h
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return inter / np.maximum(area + areas - inter, 1e-9)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Indices kept by greedy non-maximum suppression, best score first (ties: lower index first)."""
    order = np.lexsort((np.arange(len(scores)), -scores))
    keep: list[int] = []
    while len(order):
        best, order = order[0], order[1:]
        keep.append(int(best))
        if len(order):
            order = order[box_iou(boxes[best], boxes[order]) <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def decode(heads: Sequence[tuple[np.ndarray, np.ndarray]], image_size: tuple[int, int], score_threshold: float,
           iou_threshold: float = 0.6, max_detections: int = 100, classes: Sequence[int] | None = None,
           strides: Sequence[int] = STRIDES) -> Decoded:
    """Boxes of one image from its heads: per stride, (class scores (N, 80), side logits (N, 44)).

    `image_size` is the network input's (height, width); `classes` the COCO indices to decode
    (default: those of `COCO_TYPES`). Raises ValueError when a head's size does not fit the
    image's grid."""
    if len(heads) != len(strides):
        raise ValueError(f"{len(heads)} heads for {len(strides)} strides")
    wanted = np.asarray(sorted(COCO_TYPES) if classes is None else list(classes), dtype=np.int64)
    boxes, scores, labels = [], [], []
    for (cls, reg), stride, (rows, cols) in zip(heads, strides, grid_sizes(image_size, strides)):
        if cls.shape != (rows * cols, NUM_CLASSES) or reg.shape != (rows * cols, 4 * BINS):
            raise ValueError(f"stride {stride}: heads {cls.shape}, {reg.shape} do not fit a "
                             f"{rows}x{cols} grid of {NUM_CLASSES} classes and {4 * BINS} side bins")
        cell, k = np.nonzero(cls[:, wanted] >= score_threshold)
        if not len(cell):
            continue
        sides = distances(reg[np.unique(cell)]) * stride
        sides = sides[np.searchsorted(np.unique(cell), cell)]
        cx = (cell % cols + 0.5) * stride
        cy = (cell // cols + 0.5) * stride
        boxes.append(np.stack([cx - sides[:, 0], cy - sides[:, 1], cx + sides[:, 2], cy + sides[:, 3]], axis=1))
        scores.append(cls[cell, wanted[k]])
        labels.append(wanted[k])
    if not boxes:
        return Decoded(np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.int64))
    boxes_all = np.concatenate(boxes).astype(np.float64)
    scores_all = np.concatenate(scores).astype(np.float64)
    labels_all = np.concatenate(labels)
    kept = []
    for label in np.unique(labels_all):
        members = np.nonzero(labels_all == label)[0]
        kept.append(members[nms(boxes_all[members], scores_all[members], iou_threshold)])
    keep = np.concatenate(kept)
    keep = keep[np.lexsort((keep, -scores_all[keep]))][:max_detections]
    return Decoded(boxes_all[keep], scores_all[keep], labels_all[keep])
