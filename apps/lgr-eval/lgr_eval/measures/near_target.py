"""Standing within success distance of the target unseen (issue 13): did the robot, at some
viewpoint, stand within the success distance (DESIGN §7: 1.0 m of an instance's footprint) of a
target instance, and then drive on instead of ending the episode there? And why did it not stop?

Measured in process from the simulator's ground truth (the services never see it), so the
record's fields are None in `--mode services`. Per episode:

- `near_viewpoint`: the first viewpoint captured within success distance (None: never);
- `near_cause`: what the robot knew there, the first that applies of
    `not_visible`  no target instance covers `min_pixel_area` pixels in any of the 8 views
                   (occluded, below or above the camera's view, hidden by furniture);
    `not_detected` visible, but the detector reported no target at that viewpoint;
    `unconfirmed`  detected, but no target object of the map near the instance had
                   `target_min_detections` detections yet (the robot verifies before it believes);
    `confirmed`    the map held a confirmed target there: the robot knew, and drove anyway;
- `near_sight`: for `not_visible`, why, from the views' geometry: `in_sight` (some of its pixels
  show, fewer than `min_pixel_area`), `occluded` (its box projects into a view, yet none of its
  pixels shows: a wall or furniture in front; the success distance is straight-line, so a
  target through a wall counts as near) or `out_of_frame` (no point of a near instance's box
  projects into any view: below the camera's view when close; the camera's 34° vertical field
  of view, 0.88 m up, sees the floor only from 2.8 m);
- `left_near`: after that viewpoint the robot ended a move outside the success region (it did
  not end the episode where it stood);
- `driven_after_near_m`: the path driven from that viewpoint to the end of the episode.

"Stood by the target unseen" is `left_near` true. `NearTracker` follows one episode; the rest
are plain functions of the views, detections and map the in-process stack watches.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from lgr_navigator.measures import EpisodeOutcome, measure

CAUSES = ("not_visible", "not_detected", "unconfirmed", "confirmed")
SIGHTS = ("out_of_frame", "occluded", "in_sight")
FIELDS = {"near_viewpoint": int | None, "near_cause": str | None, "near_sight": str | None,
          "left_near": bool | None, "driven_after_near_m": float | None}
"""The EpisodeRecord fields this module fills, registered as measures that read the in-process
stack's notes (`inprocess.StackRobot.episode_notes`; None where a backend has none: services mode)."""


def _from_notes(name: str) -> Callable[[EpisodeOutcome], object]:
    return lambda outcome: outcome.notes.get(name)


for _name, _kind in FIELDS.items():
    measure(_name, _kind, required=False)(_from_notes(_name))


def target_pixels(views: Iterable, target_type: str) -> int:
    """The largest pixel area any instance of `target_type` covers in one of the views (their
    `instances` id images and `instance_labels`); 0 when none shows, or the views carry no ids."""
    from lgr_common import imaging

    best = 0
    for view in views:
        if view.instances is None:
            continue
        ids = [i for i, label in view.instance_labels.items() if label == target_type]
        if not ids:
            continue
        image = imaging.decode_instances(view.instances)
        counts = np.bincount(image.ravel(), minlength=max(ids) + 1)
        best = max(best, max(int(counts[i]) for i in ids))
    return best


def box_points(position: tuple[float, float, float], size: tuple[float, float, float], footprint: np.ndarray,
               heights: int = 5) -> np.ndarray:
    """(N, 3) world points on an object's box: its footprint's corners, edge midpoints and
    centre, each at `heights` levels from the bottom to the top of the box."""
    corners = np.asarray(footprint, dtype=np.float64).reshape(-1, 2)
    ring = np.concatenate([corners, (corners + np.roll(corners, -1, axis=0)) / 2, corners.mean(axis=0, keepdims=True)])
    levels = np.linspace(position[1] - size[1] / 2, position[1] + size[1] / 2, heights)
    return np.array([(x, y, z) for y in levels for x, z in ring])


def sight(views: Iterable, points: np.ndarray, visible_pixels: int) -> str:
    """Why an object is not visible (SIGHTS, module docstring): `in_sight` when some of its
    pixels show (too few), else `occluded` when a point of its box (`points`, (N, 3) world)
    projects into one of the views (pinhole intrinsics, camera pose) and yet none of its pixels
    shows there, else `out_of_frame`."""
    if visible_pixels > 0:
        return "in_sight"
    homogeneous = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    for view in views:
        k = view.intrinsics
        cam = homogeneous @ np.linalg.inv(np.asarray(view.camera_to_world, dtype=np.float64).reshape(4, 4)).T
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = k.cx + k.fx * cam[:, 0] / z
            v = k.cy + k.fy * cam[:, 1] / z
        if np.any((z > 1e-3) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)):
            return "occluded"
    return "out_of_frame"


def detected(detections, target: str) -> bool:
    """Whether any view of a DetectionsMessage (or None) reports the target label."""
    if detections is None:
        return False
    wanted = target.strip().lower()
    return any(d.label.strip().lower() == wanted for v in detections.views for d in v.detections)


def fused_count(objects: Iterable, target: str, near: Callable[[float, float], bool]) -> int:
    """Detections fused into the map's target objects that lie near a true instance (`near`
    of their x, z), the most of any; 0 when none."""
    wanted = target.strip().lower()
    return max((o.count for o in objects if o.label.strip().lower() == wanted and near(o.position[0], o.position[2])),
               default=0)


def cause(pixels: int, seen: bool, count: int, min_pixels: int, min_detections: int) -> str:
    """The first of CAUSES that applies (module docstring)."""
    if pixels < min_pixels:
        return "not_visible"
    if not seen:
        return "not_detected"
    if count < min_detections:
        return "unconfirmed"
    return "confirmed"


def footprint_distance(footprint: np.ndarray, xz: tuple[float, float]) -> float:
    """Metres from a point to a footprint polygon (0 inside)."""
    from lgr_simulator import planar

    if planar.point_in_polygon(xz[0], xz[1], footprint):
        return 0.0
    a, b = planar.polygon_edges(footprint)
    return float(planar.segment_distance(np.array([xz]), a, b).min())


def explain(views, detections, objects: Iterable, instances: Iterable, target: str, success_distance_m: float,
            min_pixels: int, min_detections: int) -> tuple[str, str | None]:
    """What the robot knew at a viewpoint within success distance: (cause, sight), the sight only
    for `not_visible` (module docstring). `views`, `detections`: that viewpoint's ViewsMessage and
    DetectionsMessage; `objects`: the map's objects after it; `instances`: the ground truth's
    instances of the target type (`object_type`, `position`, `size`, `footprint`); `target`: its
    label."""
    instances = list(instances)

    def near(x: float, z: float) -> bool:
        return any(footprint_distance(i.footprint, (x, z)) <= success_distance_m for i in instances)

    pixels = target_pixels(views.views, instances[0].object_type) if instances else 0
    found = cause(pixels, detected(detections, target), fused_count(objects, target, near), min_pixels, min_detections)
    here = (views.pose.x, views.pose.z)
    close = [i for i in instances if footprint_distance(i.footprint, here) <= success_distance_m]
    if found != "not_visible" or not close:
        return found, None
    points = np.concatenate([box_points(i.position, i.size, i.footprint) for i in close])
    return found, sight(views.views, points, pixels)


@dataclass
class NearTracker:
    """One episode's measure: told each viewpoint's distance to the target (and, when within
    success distance, what the robot knew), each move's end, and the episode's path."""

    success_distance_m: float
    near_viewpoint: int | None = None
    near_cause: str | None = None
    near_sight: str | None = None
    near_path_m: float = 0.0
    left_near: bool = False

    def is_near(self, footprint_distance_m: float) -> bool:
        return footprint_distance_m <= self.success_distance_m

    def viewpoint(self, index: int, footprint_distance_m: float, path_m: float,
                  why: Callable[[], str | tuple[str, str | None]]) -> None:
        """A viewpoint captured `footprint_distance_m` from the nearest target footprint after
        `path_m` of driving; `why` (asked only at the first near one) gives its cause, or its
        cause and sight."""
        if self.near_viewpoint is None and self.is_near(footprint_distance_m):
            answer = why()
            cause_, sight_ = answer if isinstance(answer, tuple) else (answer, None)
            self.near_viewpoint, self.near_path_m, self.near_cause, self.near_sight = index, path_m, cause_, sight_

    def moved(self, footprint_distance_m: float) -> None:
        """A move ended this far from the nearest target footprint."""
        if self.near_viewpoint is not None and not self.is_near(footprint_distance_m):
            self.left_near = True

    def measures(self, path_m: float) -> dict:
        """The record's fields (FIELDS) once the episode has driven `path_m` in all."""
        if self.near_viewpoint is None:
            return {"near_viewpoint": None, "near_cause": None, "near_sight": None, "left_near": False,
                    "driven_after_near_m": None}
        return {"near_viewpoint": self.near_viewpoint, "near_cause": self.near_cause, "near_sight": self.near_sight,
                "left_near": self.left_near, "driven_after_near_m": round(max(path_m - self.near_path_m, 0.0), 3)}


def summarise_near(records: list) -> dict[str, dict]:
    """{policy: {"measured", "stood_near", "left_near", "driven_after_m" (mean over those that
    left), "success_after_leaving", causes...}} over the records that carry the measure."""
    out: dict[str, dict] = {}
    for record in records:
        if record.left_near is None:
            continue
        cell = out.setdefault(record.policy, {"measured": 0, "stood_near": 0, "left_near": 0, "driven_after_m": [],
                                              "success_after_leaving": 0, **{c: 0 for c in CAUSES},
                                              **{c: 0 for c in SIGHTS}})
        cell["measured"] += 1
        if record.near_viewpoint is None:
            continue
        cell["stood_near"] += 1
        if record.left_near:
            cell["left_near"] += 1
            cell["driven_after_m"].append(record.driven_after_near_m or 0.0)
            cell["success_after_leaving"] += int(record.success)
            if record.near_cause in CAUSES:
                cell[record.near_cause] += 1
            if record.near_sight in SIGHTS:
                cell[record.near_sight] += 1
    for cell in out.values():
        driven = cell["driven_after_m"]
        cell["driven_after_m"] = float(np.mean(driven)) if driven else None
    return out


def near_markdown(summary: dict[str, dict]) -> list[str]:
    """The summary.md section (empty when no record carries the measure)."""
    if not summary:
        return []
    lines = ["## Stood within success distance, drove on", "",
             "Episodes where a viewpoint was captured within the success distance of a target instance "
             "(ground truth), and those where the robot then left the success region; what it knew at the "
             "first such viewpoint (near_target.py; the not-visible ones split by sight); driven: mean metres "
             "after it, over those that left.", "",
             "| policy | measured | stood near | left | driven after (m) | succeeded anyway | "
             + " | ".join(CAUSES + SIGHTS) + " |", "|---|" + "---|" * (6 + len(CAUSES) + len(SIGHTS))]
    for policy, c in summary.items():
        driven = f"{c['driven_after_m']:.1f}" if c["driven_after_m"] is not None else "–"
        lines.append(f"| {policy} | {c['measured']} | {c['stood_near']} | {c['left_near']} | {driven} | "
                     f"{c['success_after_leaving']} | " + " | ".join(str(c[k]) for k in CAUSES + SIGHTS) + " |")
    lines.append("")
    return lines
