"""The `semantic` detector: a simulator's instance segmentation through a detector's error model.

It reads only what a view carries: `instances` (per-pixel ids), `instance_labels` (the object
type of each id) and the depth. Never ground truth from anywhere else, so a robot or another
simulator with a semantic sensor is detected the same way. A view without `instances` yields no
detections. RGB is not read.
"""

from __future__ import annotations

import numpy as np
from lgr_common import imaging
from lgr_common.messages import Detection, DetectionsMessage, View, ViewDetections, ViewsMessage
from lgr_common.vocabulary import label_of

from lgr_perception.config import PerceptionConfig
from lgr_perception.confusion import DETECTABLE_TYPES
from lgr_perception.localisation import Localised, instance_pixels, localise
from lgr_perception.noise import confused_types, detection_probability, false_positives, scores, view_rng
from lgr_perception.segmentation import segment

_DETECTABLE = frozenset(DETECTABLE_TYPES)


class SemanticDetector:
    name = "semantic"

    def __init__(self, config: PerceptionConfig) -> None:
        self.config = config
        self.noise = config.noise

    def detect(self, views: ViewsMessage) -> DetectionsMessage:
        """Detections of every view; raises ContractError when a payload cannot be decoded."""
        return self._detect(views, masks=False)[0]

    def detect_with_masks(self, views: ViewsMessage) -> tuple[DetectionsMessage, list[list[np.ndarray]]]:
        """The detections and, per view, the (H, W) boolean mask of each detection, in order: the
        instance's pixels, or a false positive's box (for `lgr perception eval`)."""
        return self._detect(views, masks=True)

    def _detect(self, views: ViewsMessage, masks: bool) -> tuple[DetectionsMessage, list[list[np.ndarray]]]:
        per_view = [self._detect_view(views, v, masks) for v in views.views]
        message = DetectionsMessage(
            robot_id=views.robot_id, episode_id=views.episode_id, viewpoint=views.viewpoint, pose=views.pose,
            detector=f"{self.name}:{self.noise.name}",
            views=[ViewDetections(index=v.index, heading_deg=v.heading_deg, detections=d)
                   for v, (d, _) in zip(views.views, per_view)],
        )
        return message, [m for _, m in per_view]

    def _detect_view(self, views: ViewsMessage, view: View, masks: bool = False
                     ) -> tuple[list[Detection], list[np.ndarray]]:
        depth = imaging.decode_depth(view.depth)
        if view.instances is None:
            return [], []
        ids = imaging.decode_instances(view.instances)
        noise, config = self.noise, self.config.localisation
        camera_to_world = np.asarray(view.camera_to_world, dtype=np.float64).reshape(4, 4)
        instances = segment(ids, view.instance_labels, _DETECTABLE, noise.min_pixel_area)
        k = len(instances)
        region, rows, cols = instance_pixels(ids, depth, instances, config)
        located = localise(region, rows, cols, k, depth, view.intrinsics, camera_to_world, config)

        rng = view_rng(self.config.seed, views.episode_id, views.viewpoint, view.index)
        u_detect, u_confuse, u_pick, z = rng.random(k), rng.random(k), rng.random(k), rng.standard_normal(k)
        range_m = np.where(np.isfinite(located.ranges), located.ranges, view.intrinsics.depth_max_m)
        probability = detection_probability(noise, instances.area, range_m)
        detected = np.flatnonzero(u_detect < probability)
        types = confused_types(noise, [instances.types[i] for i in detected], u_confuse[detected], u_pick[detected])
        score = scores(noise, probability[detected], z[detected])
        out = [
            _detection(t, s, instances.boxes[i], int(instances.area[i]), located, i)
            for t, s, i in zip(types, score, detected)
        ]
        shapes = [("id", int(instances.ids[i])) for i in detected]
        spurious = self._false_positives(rng, depth, view, camera_to_world)
        out += spurious
        shapes += [("box", d.box) for d in spurious]
        order = sorted(range(len(out)), key=lambda j: (-out[j].score, -out[j].pixel_area, out[j].label))
        return [out[j] for j in order], [_mask(ids, *shapes[j]) for j in order] if masks else []

    def _false_positives(self, rng: np.random.Generator, depth: np.ndarray, view: View,
                         camera_to_world: np.ndarray) -> list[Detection]:
        spurious = false_positives(self.noise, rng, depth)
        if not spurious:
            return []
        regions, all_rows, all_cols = [], [], []
        for i, (_, (x0, y0, x1, y1), _) in enumerate(spurious):
            rows, cols = np.nonzero(np.isfinite(depth[y0:y1, x0:x1]))
            regions.append(np.full(len(rows), i))
            all_rows.append(rows + y0)
            all_cols.append(cols + x0)
        located = localise(np.concatenate(regions), np.concatenate(all_rows), np.concatenate(all_cols),
                           len(spurious), depth, view.intrinsics, camera_to_world, self.config.localisation)
        return [
            _detection(t, s, box, int(located.support[i]), located, i) for i, (t, box, s) in enumerate(spurious)
        ]


def _detection(object_type: str, score: float, box, pixel_area: int, located: Localised, i: int) -> Detection:
    position = located.positions[i]
    found = bool(np.isfinite(position[0]))
    return Detection(
        label=label_of(object_type), score=float(score), box=tuple(int(v) for v in box), pixel_area=pixel_area,
        position=tuple(float(v) for v in position) if found else None,
        range_m=float(located.ranges[i]) if found else None,
    )


def _mask(ids: np.ndarray, kind: str, what) -> np.ndarray:
    if kind == "id":
        return ids == what
    mask = np.zeros(ids.shape, dtype=bool)
    x0, y0, x1, y1 = what
    mask[y0:y1, x0:x1] = True
    return mask
