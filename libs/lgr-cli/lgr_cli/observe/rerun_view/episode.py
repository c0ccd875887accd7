"""One episode's recording: its own stream, timeline and drawing state (`EpisodeLog`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import rerun as rr

from lgr_common.messages import (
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

from lgr_cli.observe.rerun_view.entities import (PATH, PLANNED, SIM_TIME, TIMELINE, log_detections, log_map, log_path,
                                                 log_pose, log_ranking, log_views)
from lgr_cli.observe.rerun_view.layout import blueprint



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
