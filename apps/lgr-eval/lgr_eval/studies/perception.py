"""`lgr perception eval`: detection quality on rendered views, against the simulator's ground truth.

    lgr perception eval --house data/houses/procthor_4room_mq1.json --samples 20 --seed 0 [--noise perfect]

At N reachable robot positions drawn with the seed (`GroundTruth.sample_poses`), the simulator
renders the 8 views (`Simulator.views_at`) and the detector detects them. Per view:

- a ground-truth instance is *visible* when its type is detectable (`DETECTABLE_TYPES`: not a
  building part) and its mask in the view's segmentation holds at least the noise model's
  `min_pixel_area` pixels;
- detections, best score first, are matched greedily to the unmatched visible instance with the
  same label and the highest box IoU, if that IoU is at least 0.5 (COCO's AP50 rule). A matched
  detection is a true positive of the instance's type; an unmatched detection a false positive
  of its own label; an unmatched visible instance a false negative (a confused label is both);
- precision(type) = TP / (TP + FP) over detections labelled `type`, recall(type) = TP / visible
  instances of `type` (null where the denominator is 0);
- the localisation error of a true positive is the horizontal distance from its position to
  its instance's footprint (0 inside it); reported as the median over true positives that have
  a position, with the 90th percentile.

Recall is also broken down by range: the horizontal distance from the robot to the instance's
footprint. The output is JSON on stdout, the same for the same arguments.

Masks. When the detector gives a mask per detection (`detect_with_masks`: both `semantic` and
`learned` do), the IoU above is the masks' (the instance's mask = its pixels in the view's
segmentation), else the boxes'. `ap50` per type is COCO's mask AP at IoU 0.5: detections of the
type over all views ranked by score, precision interpolated (monotone) at 101 recall points.
`by_range` splits per type precision, recall and AP50 into < 2 m, 2-4 m and > 4 m: a visible
instance and its true positive fall in the instance's range bin, a false positive in the bin of
its own position's horizontal range (the last bin when it has none). `targets_within_3m` pools
the six ObjectNav targets over instances and detections within 3 m (the issue's goal: recall
>= 0.7 at precision >= 0.85), with each target's row. Several `--house` (or `--set report`)
are pooled into one report.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from lgr_common import imaging
from lgr_common.messages import Detection, HouseRef, RobotPose, View
from lgr_common.vocabulary import TARGET_TYPES, label_of
from lgr_perception import PerceptionConfig, build_detector
from lgr_perception.calibration import fit_noise_model
from lgr_perception.config import LocalisationConfig
from lgr_perception.confusion import CONFUSABLE, DETECTABLE_TYPES
from lgr_perception.localisation import instance_pixels, localise
from lgr_perception.segmentation import segment
from lgr_simulator import planar
from lgr_simulator.groundtruth import Instance
from lgr_simulator.simulator import Simulator


IOU_THRESHOLD = 0.5
RANGE_BINS_M = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, float("inf"))
REPORT_BINS_M = (0.0, 2.0, 4.0, float("inf"))
"""The issue's range split: < 2 m, 2-4 m, > 4 m."""
TARGET_RANGE_M = 3.0
TARGET_LABELS = tuple(label_of(t) for t in TARGET_TYPES)
_DETECTABLE = frozenset(DETECTABLE_TYPES)


@dataclass
class Tally:
    """What every view of the evaluation gave: one record per detection and per visible instance."""

    detections: list[tuple[str, float, bool, float]] = field(default_factory=list)
    """(label, score, true positive, range m) of every detection."""
    instances: list[tuple[str, float, bool]] = field(default_factory=list)
    """(label, range m, found) of every visible instance."""
    errors: dict[str, list[float]] = field(default_factory=dict)
    views: int = 0
    without_position: int = 0
    calibration: list[tuple[int, float, bool, bool, bool]] = field(default_factory=list)
    """(pixel area, camera range m, found under any label, under a look-alike's label, the type
    has look-alikes) of every visible instance: what `fit_noise_model` needs."""
    unexplained: int = 0
    """Detections that overlap no visible instance under any label (the noise model's false positives)."""

    def add_view(self, view: View, found: list[Detection], robot: RobotPose, min_area: int,
                 truth: dict[int, Instance], masks: list[np.ndarray] | None = None) -> None:
        """Score the detections `found` (with their masks, if given) in `view`, seen by a robot at `robot`."""
        self.views += 1
        if view.instances is None:
            raise ValueError("the simulator's views carry no instance segmentation")
        ids = imaging.decode_instances(view.instances)
        instances = segment(ids, view.instance_labels, _DETECTABLE, min_area)
        labels = [truth[int(i)].label for i in instances.ids]
        ranges = [_footprint_distance(truth[int(i)], robot.x, robot.z) for i in instances.ids]
        matched = np.zeros(len(instances), dtype=bool)
        order = sorted(range(len(found)), key=lambda j: -found[j].score)
        for j in order:
            detection = found[j]
            ious = self._ious(detection, None if masks is None else masks[j], ids, instances)
            best, best_iou = -1, IOU_THRESHOLD
            for k, label in enumerate(labels):
                if not matched[k] and label == detection.label and ious[k] >= best_iou:
                    best, best_iou = k, ious[k]
            if best < 0:
                own = (math.hypot(detection.position[0] - robot.x, detection.position[2] - robot.z)
                       if detection.position is not None else math.inf)
                self.detections.append((detection.label, detection.score, False, own))
                continue
            matched[best] = True
            self.detections.append((detection.label, detection.score, True, ranges[best]))
            if detection.position is None:
                self.without_position += 1
            else:
                x, _, z = detection.position
                error = _footprint_distance(truth[int(instances.ids[best])], x, z)
                self.errors.setdefault(detection.label, []).append(error)
        self.instances.extend(zip(labels, ranges, matched.tolist()))
        self._calibration(view, found, masks, ids, instances, matched)

    def _calibration(self, view: View, found: list[Detection], masks: list[np.ndarray] | None, ids: np.ndarray,
                     instances, matched: np.ndarray) -> None:
        """Which missed instances were found under another label, and which detections explain nothing."""
        confused = np.zeros(len(instances), dtype=bool)
        taken = matched.copy()
        for j in sorted(range(len(found)), key=lambda j: -found[j].score):
            ious = self._ious(found[j], None if masks is None else masks[j], ids, instances)
            if len(ious) and ious.max() >= IOU_THRESHOLD:
                k = int(np.argmax(ious))
                if label_of(instances.types[k]) == found[j].label:
                    continue  # a true positive (or a duplicate of one)
                if not taken[k]:
                    taken[k] = confused[k] = True
                continue
            self.unexplained += 1
        depth = imaging.decode_depth(view.depth)
        config = LocalisationConfig()
        region, rows, cols = instance_pixels(ids, depth, instances, config)
        located = localise(region, rows, cols, len(instances), depth, view.intrinsics,
                           np.asarray(view.camera_to_world, dtype=np.float64).reshape(4, 4), config)
        for k in range(len(instances)):
            self.calibration.append((int(instances.area[k]), float(located.ranges[k]), bool(matched[k] or confused[k]),
                                     bool(confused[k]), instances.types[k] in CONFUSABLE))

    def fitted_noise(self) -> dict:
        """The `semantic` error model fitted to these errors (`lgr_perception.calibration`)."""
        area, range_m, found, confused, lookalike = (np.array(c) for c in zip(*self.calibration))
        noise = fit_noise_model(area, range_m, found, int(confused.sum()), int((found & lookalike).sum()),
                                self.unexplained, self.views)
        return {k: v for k, v in asdict(noise).items()}

    @staticmethod
    def _ious(detection: Detection, mask: np.ndarray | None, ids: np.ndarray, instances) -> np.ndarray:
        if mask is None:
            return np.array([box_iou(detection.box, b) for b in instances.boxes])
        if len(instances) == 0:
            return np.zeros(0)
        inter = np.bincount(ids[mask].ravel(), minlength=int(ids.max()) + 1)[instances.ids]
        union = instances.area + int(mask.sum()) - inter
        return inter / np.maximum(union, 1)

    def report(self) -> dict:
        tp_all = sum(1 for d in self.detections if d[2])
        errors = [e for values in self.errors.values() for e in values]
        labels = sorted({i[0] for i in self.instances} | {d[0] for d in self.detections})
        rows = {label: self._row(label, 0.0, math.inf) for label in labels}
        for label, row in rows.items():
            row["median_localisation_error_m"] = _quantile(self.errors.get(label, []), 0.5)
        old_bins = np.digitize([i[1] for i in self.instances], RANGE_BINS_M[1:-1])
        found = np.array([i[2] for i in self.instances], dtype=bool)
        return {
            "precision": _ratio(tp_all, len(self.detections)),
            "recall": _ratio(tp_all, len(self.instances)),
            "median_localisation_error_m": _quantile(errors, 0.5),
            "p90_localisation_error_m": _quantile(errors, 0.9),
            "true_positives": tp_all, "false_positives": len(self.detections) - tp_all,
            "visible": len(self.instances),
            "true_positives_without_position": self.without_position,
            "per_type": rows,
            "recall_by_range_m": {
                _bin_name(b): {"recall": _ratio(int(found[old_bins == b].sum()), int((old_bins == b).sum())),
                               "visible": int((old_bins == b).sum())}
                for b in range(len(RANGE_BINS_M) - 1) if (old_bins == b).any()
            },
            "by_range": {
                _range_name(lo, hi): {label: row for label in labels
                                      if (row := self._row(label, lo, hi))["visible"] or row["fp"]}
                for lo, hi in zip(REPORT_BINS_M[:-1], REPORT_BINS_M[1:])
            },
            "targets_within_3m": {
                "all": self._row(TARGET_LABELS, 0.0, TARGET_RANGE_M),
                **{label: self._row(label, 0.0, TARGET_RANGE_M) for label in TARGET_LABELS},
            },
        }

    def _row(self, label: str | tuple[str, ...], lo: float, hi: float) -> dict:
        """Precision, recall and AP50 of one label (or several pooled) within [lo, hi) metres."""
        wanted = {label} if isinstance(label, str) else set(label)
        dets = [d for d in self.detections if d[0] in wanted and lo <= d[3] < hi]
        visible = sum(1 for i in self.instances if i[0] in wanted and lo <= i[1] < hi)
        tp = sum(1 for d in dets if d[2])
        return {"precision": _ratio(tp, len(dets)), "recall": _ratio(tp, visible),
                "ap50": average_precision([(d[1], d[2]) for d in dets], visible),
                "tp": tp, "fp": len(dets) - tp, "visible": visible}


def average_precision(scored: list[tuple[float, bool]], positives: int) -> float | None:
    """COCO's AP: precision made monotone, averaged at 101 recall points (None without positives)."""
    if positives == 0:
        return None
    if not scored:
        return 0.0
    ranked = sorted(scored, key=lambda s: -s[0])
    hits = np.cumsum([t for _, t in ranked])
    precision = hits / np.arange(1, len(ranked) + 1)
    recall = hits / positives
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    points = np.linspace(0.0, 1.0, 101)
    at = np.searchsorted(recall, points, side="left")
    return round(float(np.where(at < len(precision), precision[np.minimum(at, len(precision) - 1)], 0.0).mean()), 4)


def box_iou(a, b) -> float:
    """IoU of pixel boxes (x0, y0, x1, y1), x1 and y1 exclusive."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = float(w * h)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union


def evaluate(house: str | Path, samples: int, seed: int, config: PerceptionConfig,
             simulator: Simulator | None = None) -> dict:
    """Detection quality of the detector `config` names on `samples` viewpoints of `house`."""
    return evaluate_houses([Path(house)], samples, seed, config, simulator)


def evaluate_houses(houses: list[Path], samples: int, seed: int, config: PerceptionConfig,
                    simulator: Simulator | None = None, fit_noise: bool = False) -> dict:
    """One report pooled over `samples` viewpoints of each house; with `fit_noise`, the
    `semantic` error model fitted to the detector's errors (`fitted_noise`)."""
    sim = simulator or Simulator(robot_id="perception-eval")
    detector = build_detector(config)
    with_masks = getattr(detector, "detect_with_masks", None)
    tally, name, total = Tally(), config.detector, 0
    try:
        for path in houses:
            ref = HouseRef(house_id=path.stem, path=str(path.resolve()))
            sim.load_house(ref)
            truth = {instance.id: instance for instance in sim.ground_truth.instances}
            poses = sim.ground_truth.sample_poses(samples, seed)
            total += len(poses)
            for i, pose in enumerate(poses):
                views = sim.views_at(pose.x, pose.z, episode_id=f"perception-eval-s{seed}", viewpoint=i)
                detections, masks = with_masks(views) if with_masks else (detector.detect(views), None)
                name = detections.detector
                for k, (view, found) in enumerate(zip(views.views, detections.views, strict=True)):
                    tally.add_view(view, found.detections, views.pose, config.noise.min_pixel_area, truth,
                                   None if masks is None else masks[k])
    finally:
        if simulator is None:
            sim.close()
    return {
        "house": houses[0].stem if len(houses) == 1 else [p.stem for p in houses],
        "samples": total, "views": tally.views, "seed": seed, "detector": name,
        "noise": {k: v if not isinstance(v, float) or math.isfinite(v) else str(v) for k, v in asdict(config.noise).items()},
        "iou_threshold": IOU_THRESHOLD, "iou": "mask" if with_masks else "box",
        **tally.report(),
        **({"fitted_noise": tally.fitted_noise()} if fit_noise else {}),
    }


def _footprint_distance(instance: Instance, x: float, z: float) -> float:
    if planar.point_in_polygon(x, z, instance.footprint):
        return 0.0
    a, b = planar.polygon_edges(instance.footprint)
    return float(planar.segment_distance(np.array([[x, z]]), a, b).min())


def _ratio(numerator: int, denominator: int) -> float | None:
    return round(numerator / denominator, 4) if denominator else None


def _quantile(values: list[float], q: float) -> float | None:
    return round(float(np.quantile(values, q)), 4) if values else None


def _range_name(lo: float, hi: float) -> str:
    return f"<{hi:g}m" if lo == 0 else f">{lo:g}m" if hi == math.inf else f"{lo:g}-{hi:g}m"


def _bin_name(b: int) -> str:
    lo, hi = RANGE_BINS_M[b], RANGE_BINS_M[b + 1]
    return f"{lo:g}+" if hi == float("inf") else f"{lo:g}-{hi:g}"
