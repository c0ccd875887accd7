"""What the robot did, in Rerun: the one place where contract messages become Rerun entities.

    view = RerunView(parse_sink("run.rrd"))        # or "web", "spawn", "rerun+http://host:9876/proxy"
    view.observe(key, message)                     # any lgr_common message, with its bus key
    view.ground_truth(robot, episode_id, footprints)   # evaluation only
    view.close()                                   # flush; a file sink merges its recordings

It is fed by a bus tap (`lgr rerun`, started by `lgr up --rerun`; `lgr eval --mode services
--rerun`) or, in `lgr eval --mode inprocess --rerun`, by the in-process stack, which watches what
its services publish on its loopback bus: the same messages, the same entities. Every episode is a recording
of its own (application `lgr`, recording id `{robot}/{episode}`), on the timeline `viewpoint`
(and `sim_time`, the simulator's clock, where a message has it). Entities of a recording:

    /{robot}/world                  3D, metres, Z up; the house's (x, z) on the ground plane
        occupancy                   GridMap: unknown grey, free white, occupied dark (as the PNGs)
        score_map                   GridMap: the fused score map, orange, clear where 0
        frontiers                   Points3D at each frontier's goal, "f{id} #{rank} {score}"
        frontier_cells              Points3D, every frontier cell
        objects                     Points3D: the object memory (the target's type in magenta)
        robot, robot/heading        Points3D (radius of the robot), Arrows3D
        path/driven, path/planned   LineStrips3D (planned: the waypoints of the last move)
        target/ground_truth         LineStrips3D: the target instances' footprints (evaluation)
    /{robot}/views/{i}/rgb          EncodedImage as captured (no re-encoding)
    /{robot}/views/{i}/depth        EncodedDepthImage (16-bit PNG, millimetres)
    /{robot}/views/{i}/detections   Boxes2D "label score"
    /{robot}/views/{i}/instances    SegmentationImage: the view's instance masks, where it has them
    /{robot}/views/{i}/ranker       TextDocument: rank, room, score, objects of that view
    /{robot}/ranking                TextDocument: the viewpoint's ranking as a table
    /{robot}/episode                TextDocument: target, policy, how it ended
    /{robot}/metrics/*              Scalars: frontiers, objects, path length, ranker calls

Masks: detections carry boxes only (no masks on the wire); where the views carry a simulator's
instance masks they are drawn (`views/{i}/instances`, labelled by object type). The target and
the planned path are not published on the bus (they travel in queries): a bus tap shows them
when the evaluator tells it (`lgr eval --rerun`), a live `lgr rerun` does not.

Nothing here slows what it watches: `observe` only queues, and the view's own thread does the
Rerun work. A live sink whose viewer is not running (the SDK then blocks seconds in connect and
disconnect) drops what does not fit its queue, counted; a file sink keeps everything.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from lgr_common import imaging, keys
from lgr_common.geometry import heading_vector
from lgr_common.messages import (
    CellState,
    DetectionsMessage,
    JudgeResult,
    MapState,
    MoveCommand,
    NavigateCommand,
    NavigateResult,
    PoseMessage,
    ResetCommand,
    ViewsMessage,
)
from lgr_common.messages.base import Message
from lgr_common.robot import ROBOT

log = logging.getLogger(__name__)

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


# -- sinks ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Sink:
    """Where recordings go: `file` (an .rrd), `grpc` (a running viewer's URL), `web` (serve the
    SDK's web viewer and a gRPC server from this process) or `spawn` (start the native viewer)."""

    kind: str
    target: str = ""
    web_port: int = DEFAULT_WEB_PORT
    grpc_port: int = DEFAULT_GRPC_PORT


def parse_sink(text: str) -> Sink:
    """`FILE.rrd`, `rerun+http://HOST:PORT/proxy`, `web[:WEB_PORT[:GRPC_PORT]]` or `spawn`."""
    text = text.strip()
    if text.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        return Sink("grpc", text)
    if text == "spawn":
        return Sink("spawn")
    if text == "web" or text.startswith("web:"):
        parts = text.split(":")[1:]
        try:
            ports = [int(p) for p in parts]
        except ValueError:
            raise ValueError(f"bad Rerun sink {text!r}: web ports must be numbers (web:WEB_PORT:GRPC_PORT)") from None
        return Sink("web", web_port=ports[0] if ports else DEFAULT_WEB_PORT,
                    grpc_port=ports[1] if len(ports) > 1 else DEFAULT_GRPC_PORT)
    if text.endswith(".rrd"):
        return Sink("file", text)
    raise ValueError(f"bad Rerun sink {text!r}: expected FILE.rrd, rerun+http://HOST:PORT/proxy, web or spawn")


def rerun_cli() -> str:
    """The `rerun` binary the SDK's wheel ships (for `rerun rrd merge`)."""
    import rerun_cli as package

    shipped = Path(package.__file__).parent / "rerun"
    return str(shipped) if shipped.is_file() else (shutil.which("rerun") or "rerun")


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


def blueprint(root: str, map_state: MapState | None = None, views: int = 8) -> rrb.Blueprint:
    """The default layout: the map (looking straight down on the grid of `map_state`, when
    given), the 8 views (RGB with detections, depth, instance masks), the ranking, the episode."""
    contents = {"rgb": ["$origin/rgb", "$origin/detections"], "depth": ["$origin/depth"],
                "masks": ["$origin/rgb", "$origin/instances"]}

    def view_grid(kind: str) -> rrb.Grid:
        return rrb.Grid(*[rrb.Spatial2DView(name=f"{kind} {i}", origin=f"{root}/views/{i}", contents=contents[kind])
                          for i in range(views)], grid_columns=4, name=kind)

    eye = None
    if map_state is not None and map_state.grid_info.rows and map_state.grid_info.cols:
        info = map_state.grid_info
        cx = info.origin_x + info.cols * info.resolution_m / 2
        cz = info.origin_z + info.rows * info.resolution_m / 2
        height = 1.1 * max(info.cols, info.rows) * info.resolution_m + 2.0
        # Straight down, the house's +z up the screen and +x to the right, as on the PNG pictures
        # (checked in the web viewer: with Z as the eye's up the view came out turned 180°).
        eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[cx, cz, height], look_target=[cx, cz, 0],
                                eye_up=[0, 1, 0])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(name="map", origin=f"{root}/world", eye_controls=eye),
                         rrb.Horizontal(rrb.TextDocumentView(name="episode", origin=f"{root}/episode"),
                                        rrb.TimeSeriesView(name="metrics", origin=f"{root}/metrics")),
                         row_shares=[3, 1]),
            rrb.Vertical(rrb.Tabs(view_grid("rgb"), view_grid("depth"), view_grid("masks")),
                         rrb.TextDocumentView(name="ranking", origin=f"{root}/ranking"), row_shares=[3, 2]),
            column_shares=[1, 1]),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=True,
    )


# -- one episode -----------------------------------------------------------------------------------
@dataclass
class EpisodeLog:
    """One episode's recording and what it needs to draw the next message."""

    rec: rr.RecordingStream
    robot: str
    episode_id: str
    viewpoint: int = 0
    target: str | None = None
    policy: str | None = None
    driven: list[tuple[float, float]] = field(default_factory=list)
    detections: DetectionsMessage | None = None
    framed: bool = False
    """Whether the map view was pointed at the grid (on the first map)."""
    outcome: dict[str, str] = field(default_factory=dict)

    @property
    def root(self) -> str:
        return f"/{self.robot}"

    def at(self, viewpoint: int | None = None, time_s: float | None = None) -> None:
        if viewpoint is not None:
            self.viewpoint = max(self.viewpoint, viewpoint)
        self.rec.set_time(TIMELINE, sequence=self.viewpoint)
        if time_s:
            self.rec.set_time(SIM_TIME, duration=time_s)

    def observe(self, message: Message) -> None:
        rec, root = self.rec, self.root
        if isinstance(message, ViewsMessage):
            self.at(message.viewpoint, message.time_s)
            log_views(rec, root, message)
            self._drive(message.pose.x, message.pose.z, message.pose.yaw_deg)
        elif isinstance(message, DetectionsMessage):
            self.at(message.viewpoint)
            self.detections = message
            log_detections(rec, root, message)
        elif isinstance(message, MapState):
            self.at(message.viewpoint)
            if not self.framed and message.grid_info.rows and message.grid_info.cols:
                # The layout goes with the first map, so that the map view looks straight down on it.
                rec.send_blueprint(blueprint(root, message), make_active=True, make_default=True)
                self.framed = True
            log_map(rec, root, message, self.target)
            log_ranking(rec, root, message,
                        self.detections if self.detections and self.detections.viewpoint == message.viewpoint else None)
        elif isinstance(message, PoseMessage):
            self.at(None, message.time_s)
            self._drive(message.pose.x, message.pose.z, message.pose.yaw_deg)
            rec.log(f"{root}/metrics/path_length_m", rr.Scalars(message.path_length_m))
        elif isinstance(message, MoveCommand):
            self.at()
            start = self.driven[-1:] if self.driven else []
            log_path(rec, f"{root}/world/path/planned", start + list(message.waypoints), PLANNED)
        elif isinstance(message, ResetCommand):
            self.at(0)
            self.outcome["house"] = message.house.house_id
            if message.start is not None:
                self._drive(message.start.x, message.start.z, message.start.yaw_deg)
            self._episode_text()
        elif isinstance(message, NavigateCommand):
            self.target, self.policy = message.target, message.policy
            self.at()
            self._episode_text()
        elif isinstance(message, NavigateResult):
            self.at()
            if message.trajectory:
                self.driven = list(message.trajectory)
                log_path(rec, f"{root}/world/path/driven", self.driven, PATH)
            self.outcome.update(stop=message.stop_reason, viewpoints=str(message.viewpoints),
                                path=f"{message.path_length_m:.2f} m", target_seen=str(message.target_seen))
            self._episode_text()
        elif isinstance(message, JudgeResult):
            self.at()
            self.outcome.update(success="yes" if message.success else "no",
                                shortest=f"{message.shortest_path_m:.2f} m",
                                to_success=f"{message.distance_to_success_m:.2f} m")
            self._episode_text()

    def _drive(self, x: float, z: float, yaw_deg: float) -> None:
        if not self.driven or self.driven[-1] != (x, z):
            self.driven.append((x, z))
        log_path(self.rec, f"{self.root}/world/path/driven", self.driven, PATH)
        log_pose(self.rec, self.root, x, z, yaw_deg)

    def _episode_text(self) -> None:
        lines = [f"**{self.episode_id}** (robot `{self.robot}`)", "",
                 f"target: **{self.target or '(not on the bus)'}**" + (f" · policy `{self.policy}`" if self.policy else "")]
        lines += [f"- {k}: {v}" for k, v in self.outcome.items()]
        self.rec.log(f"{self.root}/episode", rr.TextDocument("\n".join(lines), media_type="text/markdown"))


# -- the view ------------------------------------------------------------------------------------
class RerunView:
    """Contract messages in, one Rerun recording per episode out. Thread-safe: callers only
    queue; one thread of the view's own does the Rerun work, in arrival order."""

    def __init__(self, sink: Sink, max_open: int = 16, capacity: int = 256) -> None:
        self.sink, self.max_open = sink, max_open
        self.episodes: OrderedDict[tuple[str, str], EpisodeLog] = OrderedDict()
        self.recordings = 0
        self.skipped = 0
        self.dropped = 0
        """Messages a live sink let go because its viewer did not keep up (or is not there)."""
        self.failures = 0
        self.unreachable = False
        """Whether a live sink's viewer could not be reached when closing."""
        self._up: bool | None = None
        self._probed_at = -1e9
        self._queue: queue.Queue = queue.Queue(maxsize=capacity)
        self._closed = False
        self._url: str | None = None
        self._parts: list[Path] = []
        self._parts_dir: Path | None = None
        self._hub: rr.RecordingStream | None = None
        self._flush_s = 60.0 if sink.kind == "file" else 1.0
        """How long closing waits for a recording to be written out; a viewer that is not there
        must not hold anything up for long."""
        if sink.kind == "file":
            Path(sink.target).parent.mkdir(parents=True, exist_ok=True)
            self._parts_dir = Path(tempfile.mkdtemp(prefix=".lgr-rerun-", dir=Path(sink.target).parent))
        elif sink.kind == "grpc":
            self._url = sink.target
        elif sink.kind == "web":
            # A hub stream owns the gRPC server the web viewer reads; episodes connect to it.
            self._hub = rr.RecordingStream(APPLICATION_ID, recording_id="lgr-live")
            self._url = self._hub.serve_grpc(grpc_port=sink.grpc_port)
            rr.serve_web_viewer(web_port=sink.web_port, open_browser=False, connect_to=self._url)
            log.info("Rerun web viewer at http://127.0.0.1:%d (gRPC %s)", sink.web_port, self._url)
        elif sink.kind == "spawn":
            self._hub = rr.RecordingStream(APPLICATION_ID, recording_id="lgr-live")
            self._hub.spawn(port=sink.grpc_port, connect=False)
            self._url = f"rerun+http://127.0.0.1:{sink.grpc_port}/proxy"
        self._thread = threading.Thread(target=self._work, name="rerun view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str | None:
        """The gRPC URL recordings stream to (None for a file sink)."""
        return self._url

    def _episode(self, robot: str, episode_id: str) -> EpisodeLog:
        key = (robot, episode_id)
        episode = self.episodes.get(key)
        if episode is not None:
            self.episodes.move_to_end(key)
            return episode
        if self.sink.kind == "grpc" and not self._reachable():
            raise ViewerAway(self._url)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{robot}/{episode_id}")
        if self._parts_dir is not None:
            part = self._parts_dir / f"{len(self._parts):05d}.rrd"
            self._parts.append(part)
            rec.save(part)
        else:
            rec.connect_grpc(self._url)
        rec.send_recording_name(episode_id)
        episode = self.episodes[key] = EpisodeLog(rec, robot, episode_id)
        self.recordings += 1
        rec.log(f"/{robot}/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        while len(self.episodes) > self.max_open:
            _, old = self.episodes.popitem(last=False)
            self._finish(old)
        return episode

    def observe(self, key: str, message: Message) -> None:
        """Log a message as it travelled on `key` (messages without an episode are skipped).
        Returns at once: the Rerun work is done on the view's own thread. A file sink waits for
        room in the queue (a recording keeps everything); a live one drops and counts
        (`dropped`) when the viewer cannot keep up, or is not there."""
        episode_id = getattr(message, "episode_id", None)
        if not episode_id:
            self.skipped += 1
            return
        try:
            robot = keys.robot_of(key)
        except ValueError:
            robot = getattr(message, "robot_id", None) or "robot"
        self._put((robot, episode_id, message))

    def ground_truth(self, robot: str, episode_id: str, footprints: list[np.ndarray]) -> None:
        self._put((robot, episode_id, list(footprints)))

    def _put(self, item: tuple) -> None:
        if self._closed:
            return
        if self.sink.kind == "file":
            self._queue.put(item)
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def _reachable(self) -> bool:
        """Whether the viewer's gRPC port answers (checked at most every 2 s): the SDK would
        block 5 s connecting to a port where nothing listens, and as long again to let go."""
        now = time.monotonic()
        if now - self._probed_at >= 2.0:
            self._probed_at = now
            url = urlsplit(self._url.replace("rerun+", "", 1) if self._url else "")
            try:
                with socket.create_connection((url.hostname or "127.0.0.1", url.port or DEFAULT_GRPC_PORT), 0.2):
                    self._up = True
            except OSError:
                if self._up is not False:
                    log.warning("rerun: no viewer at %s; dropping until one is there", self._url)
                self._up = False
        return bool(self._up)

    def _work(self) -> None:
        while (item := self._queue.get()) is not _STOP:
            robot, episode_id, payload = item
            try:
                episode = self._episode(robot, episode_id)
                if isinstance(payload, list):
                    log_ground_truth(episode.rec, episode.root, payload)
                else:
                    episode.observe(payload)
            except ViewerAway:
                self.dropped += 1
            except Exception:  # one bad message never stops the view
                self.failures += 1
                log.exception("rerun: could not log %s", type(payload).__name__)

    def _finish(self, episode: EpisodeLog) -> None:
        if not episode.framed:  # never had a map: the layout without a camera
            episode.rec.send_blueprint(blueprint(episode.root), make_active=True, make_default=True)
        if self.sink.kind == "file":
            _finish(episode.rec, self._flush_s)
        else:  # a viewer that is not there makes the SDK wait seconds to give up: not on us
            threading.Thread(target=_finish, args=(episode.rec, self._flush_s), daemon=True).start()

    def _finish_live(self, episode: EpisodeLog) -> None:
        if not episode.framed:
            episode.rec.send_blueprint(blueprint(episode.root), make_active=True, make_default=True)
        if not _finish(episode.rec, self._flush_s, disconnect=False):
            self.unreachable = True
            return  # disconnecting a dead connection blocks for seconds
        episode.rec.disconnect()

    def close(self) -> Path | None:
        """Log what is queued, flush every recording; a file sink merges them into its .rrd and
        returns its path. A live sink is let go without waiting for its viewer."""
        if self._closed:
            return None
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        if self.sink.kind == "file":
            for episode in self.episodes.values():
                self._finish(episode)
        else:  # every recording at once, each given the short flush timeout, then let go
            finishing = [threading.Thread(target=self._finish_live, args=(e,), daemon=True)
                         for e in self.episodes.values()]
            for thread in finishing:
                thread.start()
            for thread in finishing:
                thread.join(self._flush_s + 1.0)
            if self.unreachable:
                # Else the SDK's exit hook gives every dead connection 5 s more: drop instead.
                log.warning("rerun: the viewer at %s was not reachable; what it missed is dropped", self._url)
                rr.unregister_shutdown()
        self.episodes.clear()
        if self._hub is not None:
            _finish(self._hub, self._flush_s)
        if self._parts_dir is None:
            return None
        out = Path(self.sink.target)
        try:
            parts = [p for p in self._parts if p.is_file()]
            if len(parts) == 1:
                shutil.move(parts[0], out)
            elif parts:
                merged = subprocess.run([rerun_cli(), "rrd", "merge", *map(str, parts), "-o", str(out)],
                                        capture_output=True, text=True)
                if merged.returncode != 0:
                    raise RuntimeError(f"rerun rrd merge failed: {merged.stderr.strip()[-500:]}")
        finally:
            shutil.rmtree(self._parts_dir, ignore_errors=True)
            self._parts_dir = None
        return out if out.is_file() else None


_STOP = object()


class ViewerAway(Exception):
    """The gRPC viewer is not listening: the message is dropped (counted), nothing waits."""


def _finish(rec: rr.RecordingStream, timeout_s: float, disconnect: bool = True) -> bool:
    """Flush (and disconnect) a recording; False when its sink did not take everything in time."""
    ok = True
    try:
        rec.flush(timeout_sec=timeout_s)
    except Exception as exc:  # a viewer that went away: never fatal
        log.warning("rerun flush failed: %s", exc)
        ok = False
    if disconnect:
        rec.disconnect()
    return ok


# -- `lgr rerun`: the bus tap into Rerun --------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    """`lgr rerun [--sink SINK] [--key 'lgr/**']`: everything on the bus, into Rerun, live."""
    from lgr_common.bus import Bus
    from lgr_common.logs import setup_logging
    from lgr_common.settings import LgrSettings

    from lgr_cli.observe.tap import BusTap

    parser = argparse.ArgumentParser(prog="lgr rerun", description=main.__doc__)
    parser.add_argument("--sink", default=os.environ.get("LGR_RERUN") or "web",
                        help="FILE.rrd, rerun+http://HOST:PORT/proxy (a running viewer), web[:WEB_PORT[:GRPC_PORT]] "
                             "(serve the web viewer) or spawn (start the native viewer); default $LGR_RERUN or web")
    parser.add_argument("--key", default=f"{keys.ROOT}/**", help="Zenoh key expression to watch (default lgr/**)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    setup_logging("rerun", args.log_level)
    try:
        sink = parse_sink(args.sink)
    except ValueError as exc:
        parser.error(str(exc))

    async def run() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        view = RerunView(sink)
        if view.url:
            print(f"lgr rerun: streaming to {view.url}" + (f", web viewer http://127.0.0.1:{sink.web_port}"
                                                          if sink.kind == "web" else ""), flush=True)
        bus = Bus.open(LgrSettings())
        tap = BusTap(bus.session, args.key, lambda t: view.observe(t.key, t.message))
        try:
            if args.duration is None:
                await stop.wait()
            else:
                try:
                    await asyncio.wait_for(stop.wait(), args.duration)
                except asyncio.TimeoutError:
                    pass
        finally:
            tap.close()
            bus.close()
            out = view.close()
            print(f"lgr rerun: {view.recordings} recordings, {tap.counters.get('tap_received'):.0f} messages"
                  + (f", {view.dropped} not shown (viewer behind)" if view.dropped else "")
                  + (f", {tap.counters.get('tap_dropped'):.0f} dropped" if tap.counters.get("tap_dropped") else "")
                  + (f"; wrote {out}" if out else ""), flush=True)

    asyncio.run(run())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
