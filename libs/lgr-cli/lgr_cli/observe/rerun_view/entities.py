"""Contract messages as Rerun entities: the logging functions, one per kind of message, and
the colours (those of the PNG pictures)."""

from __future__ import annotations

import zlib
from collections.abc import Iterable

import numpy as np
import rerun as rr

from lgr_common import imaging
from lgr_common.geometry import heading_vector
from lgr_common.messages import (
    CellState,
    DetectionsMessage,
    MapState,
    ViewsMessage,
)
from lgr_common.robot import ROBOT



APPLICATION_ID = "lgr"
TIMELINE = "viewpoint"
SIM_TIME = "sim_time"
DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT = 9876, 9090
ROBOT_RADIUS_M = ROBOT.radius_m

# The colours of the PNG pictures (`lgr_eval.results.pictures`): unknown grey, free white, occupied dark.
# RGBA: the viewer draws an RGB GridMap black.
_CELL_RGB = np.zeros((256, 4), dtype=np.uint8)
_CELL_RGB[CellState.UNKNOWN], _CELL_RGB[CellState.FREE], _CELL_RGB[CellState.OCCUPIED] = (
    (190, 190, 190, 255), (255, 255, 255, 255), (40, 40, 40, 255))
SCORE_RGB = (255, 140, 0)
FRONTIER, PATH, PLANNED, ROBOT, TARGET, DETECTED = (
    (30, 90, 255), (0, 160, 60), (0, 200, 220), (20, 20, 20), (220, 0, 0), (200, 0, 200))


# -- the logging functions -----------------------------------------------------------------------
def _world(x: float, z: float, height: float = 0.0) -> list[float]:
    """A house point (x, z) and its height, in the recording's Z-up frame."""
    return [float(x), float(z), float(height)]


def _colour(label: str) -> tuple[int, int, int]:
    """A stable colour per label."""
    h = zlib.crc32(label.encode())
    return (64 + h % 160, 64 + (h >> 8) % 160, 64 + (h >> 16) % 160)


def log_views(rec: rr.RecordingStream, root: str, views: ViewsMessage) -> None:
    for view in views.views:
        base = f"{root}/views/{view.index}"
        rec.log(f"{base}/rgb", rr.EncodedImage(contents=view.rgb.data, media_type=f"image/{view.rgb.format}"))
        rec.log(f"{base}/depth", rr.EncodedDepthImage(view.depth.data, media_type="image/png", meter=1000.0,
                                                      depth_range=[0.0, 1000.0 * view.intrinsics.depth_max_m]))
        if view.instances is not None:  # a simulator's instance masks, labelled by object type
            ids = imaging.decode_instances(view.instances)
            rec.log(f"{base}/instances", rr.AnnotationContext(
                [rr.AnnotationInfo(id=int(i), label=label, color=_colour(label)) for i, label in view.instance_labels.items()
                 if 0 < int(i) < 65536]))
            rec.log(f"{base}/instances", rr.SegmentationImage(ids.astype(np.uint16), opacity=0.5))


def log_detections(rec: rr.RecordingStream, root: str, detections: DetectionsMessage) -> None:
    for view in detections.views:
        boxes = [d.box for d in view.detections]
        rec.log(f"{root}/views/{view.index}/detections", rr.Boxes2D(
            array=np.array(boxes, dtype=np.float32).reshape(-1, 4), array_format=rr.Box2DFormat.XYXY,
            labels=[f"{d.label} {d.score:.2f}" for d in view.detections],
            colors=[_colour(d.label) for d in view.detections], show_labels=True))


def frontier_ranks(state: MapState) -> dict[int, int]:
    """Rank (1 = best) of each frontier by fused score, ties by id."""
    ordered = sorted(state.frontiers, key=lambda f: (-f.score, f.id))
    return {f.id: rank for rank, f in enumerate(ordered, 1)}


def log_map(rec: rr.RecordingStream, root: str, state: MapState, target: str | None) -> None:
    info = state.grid_info
    if info.rows == 0 or info.cols == 0:
        return
    # The viewer draws a GridMap's first row at its top edge (largest y), as an image; our row 0
    # is the smallest z: flip, so the grid lies under the points logged in world coordinates.
    grid = state.grid.to_numpy()[::-1]
    fmt = dict(width=info.cols, height=info.rows, channel_datatype="U8")
    origin = _world(info.origin_x, info.origin_z)
    rec.log(f"{root}/world/occupancy", rr.GridMap(
        data=_CELL_RGB[grid].tobytes(), format=rr.components.ImageFormat(color_model="RGBA", **fmt),
        cell_size=info.resolution_m, translation=origin))
    if state.score_map is not None:
        scores = np.nan_to_num(state.score_map.to_numpy().astype(np.float64))[::-1]
        top = float(scores.max()) if scores.size else 0.0
        rgba = np.zeros((*scores.shape, 4), dtype=np.uint8)
        rgba[..., :3] = SCORE_RGB
        if top > 0:
            rgba[..., 3] = np.clip(scores / top, 0, 1) * 200
        rec.log(f"{root}/world/score_map", rr.GridMap(
            data=rgba.tobytes(), format=rr.components.ImageFormat(color_model="RGBA", **fmt),
            # An opacity below 1 is what makes the viewer blend it (alpha alone is drawn opaque).
            cell_size=info.resolution_m, translation=_world(info.origin_x, info.origin_z, 0.05), opacity=0.9))
    ranks = frontier_ranks(state)
    frontiers = sorted(state.frontiers, key=lambda f: ranks[f.id])
    top_score = max((f.score for f in frontiers), default=0.0) or 1.0
    rec.log(f"{root}/world/frontiers", rr.Points3D(
        [_world(*f.representative_xz, 0.12) for f in frontiers], radii=0.09,
        colors=[_score_colour(f.score / top_score) for f in frontiers],
        labels=[f"f{f.id} #{ranks[f.id]} {f.score:.2f}" for f in frontiers], show_labels=True))
    cells = [f.cells.to_numpy().reshape(-1, 2) for f in frontiers]
    cells_rc = np.concatenate(cells) if cells else np.zeros((0, 2))
    xs = info.origin_x + (cells_rc[:, 1] + 0.5) * info.resolution_m
    zs = info.origin_z + (cells_rc[:, 0] + 0.5) * info.resolution_m
    rec.log(f"{root}/world/frontier_cells", rr.Points3D(
        np.stack([xs, zs, np.full_like(xs, 0.08)], axis=1), radii=info.resolution_m / 2, colors=FRONTIER))
    wanted = (target or "").strip().lower()
    rec.log(f"{root}/world/objects", rr.Points3D(
        [_world(o.position[0], o.position[2], o.position[1]) for o in state.objects], radii=0.1,
        colors=[DETECTED if o.label.lower() == wanted else _colour(o.label) for o in state.objects],
        labels=[f"{o.label} ({o.count})" for o in state.objects]))
    log_pose(rec, root, state.pose.x, state.pose.z, state.pose.yaw_deg)
    rec.log(f"{root}/metrics/frontiers", rr.Scalars(len(state.frontiers)))
    rec.log(f"{root}/metrics/objects", rr.Scalars(len(state.objects)))
    rec.log(f"{root}/metrics/ranker_calls", rr.Scalars(state.ranker_calls))


def _score_colour(value: float) -> tuple[int, int, int]:
    """Blue (low) to red (high)."""
    v = float(np.clip(value, 0, 1))
    return (int(40 + 215 * v), int(90 * (1 - v)), int(255 * (1 - v)))


def log_pose(rec: rr.RecordingStream, root: str, x: float, z: float, yaw_deg: float) -> None:
    rec.log(f"{root}/world/robot", rr.Points3D([_world(x, z, 0.1)], radii=ROBOT_RADIUS_M, colors=ROBOT))
    dx, dz = heading_vector(yaw_deg)
    rec.log(f"{root}/world/robot/heading", rr.Arrows3D(origins=[_world(x, z, 0.1)],
                                                       vectors=[_world(0.5 * dx, 0.5 * dz)], colors=ROBOT))


def log_path(rec: rr.RecordingStream, entity: str, points: Iterable[tuple[float, float]], colour) -> None:
    strip = [_world(x, z, 0.1) for x, z in points]
    if len(strip) >= 2:
        rec.log(entity, rr.LineStrips3D([strip], colors=colour, radii=0.03))


def log_ground_truth(rec: rr.RecordingStream, root: str, footprints: Iterable[np.ndarray]) -> None:
    strips = [[_world(x, z, 0.1) for x, z in np.vstack([f, f[:1]])] for f in footprints if len(f)]
    rec.log(f"{root}/world/target/ground_truth", rr.LineStrips3D(strips, colors=TARGET, radii=0.04), static=True)


def log_ranking(rec: rr.RecordingStream, root: str, state: MapState, detections: DetectionsMessage | None) -> None:
    ranking = state.ranking
    if ranking is None or ranking.viewpoint != state.viewpoint:
        return
    rank_of = {view: rank for rank, view in enumerate(ranking.ranking, 1)}
    rows = ["| view | heading | rank | room | score | objects |", "|---|---|---|---|---|---|"]
    for index, heading in enumerate(ranking.headings_deg):
        room = ranking.rooms[index] if index < len(ranking.rooms) else "?"
        score = ranking.scores[index] if index < len(ranking.scores) else 0.0
        objects = ", ".join(detections.objects(index)) if detections is not None else ""
        rank = rank_of.get(index, "-")
        rows.append(f"| {index} | {heading:.0f}° | {rank} | {room} | {score:.3f} | {objects} |")
        rec.log(f"{root}/views/{index}/ranker", rr.TextDocument(
            f"rank {rank} · {room} · score {score:.3f}\n\nobjects: {objects or '(none)'}", media_type="text/markdown"))
    head = (f"**viewpoint {ranking.viewpoint}** · parse `{ranking.status}` · {ranking.llm_calls} LLM calls · "
            f"best view {ranking.ranking[0] if ranking.ranking else '-'}\n\n")
    rec.log(f"{root}/ranking", rr.TextDocument(head + "\n".join(rows), media_type="text/markdown"))
