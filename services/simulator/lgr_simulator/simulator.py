"""`Simulator`: one robot in one pybullet world, synchronous and deterministic.

The same object answers the Zenoh queryables of the service and the in-process evaluation.
Commands return their result with `error` set (never raise) for anything a caller sent wrong,
so both modes see the same thing; `views_at` and `ground_truth` are evaluation helpers and
raise `EpisodeError` when no house is loaded.

Houses (parsed, plan view, ground truth) are cached per process by content and shared by every
robot; each Simulator keeps its own worlds (pybullet clients): a few houses deep with the tiny
renderer, one with EGL (`_world_for` says why).
"""

from __future__ import annotations

import logging
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from lgr_common import imaging
from lgr_common.errors import EpisodeError, HouseError, LgrError, StartOccupied
from lgr_common.geometry import heading_of
from lgr_common.logs import log_context
from lgr_common.messages import (
    CaptureCommand,
    CaptureResult,
    EpisodesQuery,
    EpisodesResult,
    HouseRef,
    JudgeQuery,
    JudgeResult,
    MoveCommand,
    MoveResult,
    PoseMessage,
    ResetCommand,
    ResetResult,
    RobotPose,
    View,
    ViewsMessage,
)

from lgr_simulator.config import SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth, resolve_type
from lgr_simulator.house import House, digest_of, house_json, parse_house
from lgr_simulator.strata import with_stratum
from lgr_simulator.world import Frame, World

log = logging.getLogger(__name__)

BACKOFF_M = 1e-3
"""The bumper stops the robot this far (at least) before the contact point."""
WORLDS_PER_ROBOT = 3
"""Worlds a robot keeps with the tiny renderer; with EGL it keeps one (see `_world_for`)."""


@dataclass(frozen=True)
class LoadedHouse:
    house: House
    ground_truth: GroundTruth


class _HouseCache:
    """Process-wide LRU of loaded houses, keyed by (house id, content digest)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: OrderedDict[tuple, LoadedHouse] = OrderedDict()

    def load(self, ref: HouseRef, config: SimulatorConfig) -> LoadedHouse:
        data, file = house_json(ref)
        key = (ref.house_id, digest_of(data) if isinstance(data, dict) else repr(data), config)
        with self._lock:
            loaded = self._items.get(key)
            if loaded is not None:
                self._items.move_to_end(key)
                return loaded
        house = parse_house(data, ref.house_id, file)
        loaded = LoadedHouse(house, GroundTruth(house, config))
        with self._lock:
            self._items[key] = loaded
            while len(self._items) > config.house_cache:
                self._items.popitem(last=False)
        return loaded


HOUSES = _HouseCache()


@dataclass
class _Episode:
    episode_id: str
    loaded: LoadedHouse
    x: float
    z: float
    yaw_deg: float
    target_type: str | None
    shortest_path_m: float
    path_length_m: float = 0.0
    time_s: float = 0.0

    def pose(self) -> RobotPose:
        return RobotPose(x=self.x, z=self.z, yaw_deg=self.yaw_deg)


class Simulator:
    def __init__(self, robot_id: str = "robot0", config: SimulatorConfig | None = None) -> None:
        self.robot_id = robot_id
        self.config = config or SimulatorConfig()
        self._worlds: OrderedDict[str, World] = OrderedDict()
        self._episode: _Episode | None = None
        self._loaded: LoadedHouse | None = None

    # -- commands ------------------------------------------------------------------------------
    def reset(self, cmd: ResetCommand) -> ResetResult:
        with log_context(robot=self.robot_id, episode=cmd.episode_id):
            try:
                loaded = HOUSES.load(cmd.house, self.config)
                self._world_for(loaded)
                target = self._target(loaded, cmd.target)
                plan = loaded.ground_truth.plan
                if not plan.is_free(cmd.start.x, cmd.start.z):
                    raise StartOccupied(f"start ({cmd.start.x:.3f}, {cmd.start.z:.3f}) is off the floor or "
                                        f"within {self.config.robot_radius_m} m of an obstacle",
                                        x=cmd.start.x, z=cmd.start.z)
            except LgrError as exc:
                log.warning("reset failed: %s", exc.message)
                return ResetResult(episode_id=cmd.episode_id, error=exc.info())
            shortest = loaded.ground_truth.distance_to_success(cmd.start.x, cmd.start.z, target) if target else 0.0
            self._loaded = loaded
            self._episode = _Episode(cmd.episode_id, loaded, cmd.start.x, cmd.start.z, cmd.start.yaw_deg % 360.0,
                                     target, shortest)
            log.info("reset in %s at (%.2f, %.2f), target %s", loaded.house.house_id, cmd.start.x, cmd.start.z,
                     target or "-")
            return ResetResult(episode_id=cmd.episode_id, pose=self._episode.pose())

    def capture(self, cmd: CaptureCommand) -> tuple[CaptureResult, ViewsMessage | None]:
        try:
            episode = self._current(cmd.episode_id)
        except EpisodeError as exc:
            return CaptureResult(episode_id=cmd.episode_id, viewpoint=cmd.viewpoint, error=exc.info()), None
        views = self._render_views(episode.x, episode.z, cmd.episode_id, cmd.viewpoint, episode.time_s)
        # Turning once around in place takes simulated time; it ends facing where it began.
        episode.time_s += 360.0 / self.config.turn_speed_dps
        result = CaptureResult(episode_id=cmd.episode_id, viewpoint=cmd.viewpoint, pose=episode.pose(),
                               views=len(views.views))
        return result, views

    def move(self, cmd: MoveCommand) -> tuple[MoveResult, PoseMessage | None]:
        try:
            episode = self._current(cmd.episode_id)
        except EpisodeError as exc:
            return MoveResult(episode_id=cmd.episode_id, error=exc.info()), None
        plan = episode.loaded.ground_truth.plan
        driven, reached, contact = 0.0, 0, None
        position = np.array([episode.x, episode.z])
        for waypoint in cmd.waypoints:
            goal = np.array(waypoint, dtype=np.float64)
            delta = goal - position
            length = float(math.hypot(*delta))
            if length < 1e-9:
                reached += 1
                continue
            self._turn_to(episode, heading_of(*delta))
            fraction = plan.first_contact(position, goal)
            if fraction is None:
                position = goal
                driven += length
                episode.time_s += length / self.config.linear_speed_mps
                reached += 1
                continue
            direction = delta / length
            touch = position + direction * (fraction * length)
            stop = _back_off(plan, position, direction, fraction * length)
            driven += stop
            episode.time_s += stop / self.config.linear_speed_mps
            position = position + direction * stop
            contact = plan.nearest_obstacle_point(touch)
            break
        episode.x, episode.z = float(position[0]), float(position[1])
        if contact is None and cmd.final_yaw_deg is not None:
            self._turn_to(episode, cmd.final_yaw_deg)
        episode.path_length_m += driven
        bumped = contact is not None
        contact_xz = (float(contact[0]), float(contact[1])) if bumped else None
        if bumped:
            with log_context(robot=self.robot_id, episode=episode.episode_id):
                log.debug("bumped at (%.3f, %.3f)", *contact_xz)
        result = MoveResult(episode_id=cmd.episode_id, pose=episode.pose(), bumped=bumped, contact_xz=contact_xz,
                            distance_m=driven, path_length_m=episode.path_length_m, waypoints_reached=reached)
        return result, self.pose_message(bumped, contact_xz)

    def episodes(self, query: EpisodesQuery) -> EpisodesResult:
        try:
            loaded = HOUSES.load(query.house, self.config)
            truth = loaded.ground_truth
            episodes = truth.episodes(query.house.house_id, query.count, query.seed, query.targets,
                                      query.min_geodesic_m)
            if query.strata:
                episodes = [with_stratum(truth, episode) for episode in episodes]
        except LgrError as exc:
            return EpisodesResult(error=exc.info())
        return EpisodesResult(episodes=episodes)

    def judge(self, query: JudgeQuery) -> JudgeResult:
        try:
            episode = self._current(query.episode_id)
            if episode.target_type is None:
                raise EpisodeError(f"episode {query.episode_id!r} was reset without a target", episode=query.episode_id)
        except EpisodeError as exc:
            return JudgeResult(episode_id=query.episode_id, error=exc.info())
        truth = episode.loaded.ground_truth
        success = truth.is_success(episode.x, episode.z, episode.target_type)
        remaining = 0.0 if success else truth.distance_to_success(episode.x, episode.z, episode.target_type)
        if not math.isfinite(remaining):
            # Off the navigable grid's network (a pose squeezed between cells): straight-line gap.
            remaining = max(truth.footprint_distance(episode.x, episode.z, episode.target_type)
                            - self.config.success_distance_m, 0.0)
        return JudgeResult(episode_id=query.episode_id, success=success, distance_to_success_m=remaining,
                           path_length_m=episode.path_length_m, shortest_path_m=episode.shortest_path_m)

    # -- evaluation helpers --------------------------------------------------------------------
    def load_house(self, ref: HouseRef) -> House:
        """Load a house without starting an episode (for `views_at`, `render`, `ground_truth`);
        raises HouseError."""
        self._loaded = HOUSES.load(ref, self.config)
        self._world_for(self._loaded)
        return self._loaded.house

    @property
    def ground_truth(self) -> GroundTruth:
        """The loaded house's ground truth (evaluation harnesses only)."""
        if self._loaded is None:
            raise EpisodeError("no house is loaded: reset first")
        return self._loaded.ground_truth

    @property
    def house(self) -> House:
        if self._loaded is None:
            raise EpisodeError("no house is loaded: reset first")
        return self._loaded.house

    def views_at(self, x: float, z: float, episode_id: str = "views", viewpoint: int = 0) -> ViewsMessage:
        """The views from any point of the loaded house; the robot does not move."""
        if self._loaded is None:
            raise EpisodeError("no house is loaded: reset first")
        return self._render_views(x, z, episode_id, viewpoint, 0.0)

    def render(self, x: float, z: float, heading_deg: float) -> Frame:
        """One decoded frame (RGB, metric depth, instance ids) from a pose of the loaded house."""
        if self._loaded is None:
            raise EpisodeError("no house is loaded: reset first")
        return self._world_for(self._loaded).render(x, z, heading_deg)

    @property
    def renderer(self) -> str | None:
        """`egl` or `tiny` for the current house's world (None before the first reset)."""
        return self._world_for(self._loaded).renderer if self._loaded is not None else None

    def pose_message(self, bumped: bool = False, contact_xz: tuple[float, float] | None = None) -> PoseMessage:
        episode = self._current(None)
        return PoseMessage(robot_id=self.robot_id, episode_id=episode.episode_id, pose=episode.pose(),
                           time_s=episode.time_s, bumped=bumped, contact_xz=contact_xz,
                           path_length_m=episode.path_length_m)

    def close(self) -> None:
        for world in self._worlds.values():
            world.close()
        self._worlds.clear()
        self._episode = None
        self._loaded = None

    # -- internals -----------------------------------------------------------------------------
    def _current(self, episode_id: str | None) -> _Episode:
        if self._episode is None:
            raise EpisodeError("no episode is loaded: reset first", episode=episode_id)
        if episode_id is not None and episode_id != self._episode.episode_id:
            raise EpisodeError(f"episode {episode_id!r} is not loaded (current: {self._episode.episode_id!r})",
                               episode=episode_id, current=self._episode.episode_id)
        return self._episode

    def _world_for(self, loaded: LoadedHouse) -> World:
        key = loaded.house.digest
        world = self._worlds.get(key)
        if world is None or world.closed:  # closed by another robot's EGL world on this thread
            # pybullet's EGL plugin makes its context current once, when it loads, and unloading
            # one releases the thread's context: two EGL worlds on a thread render into each
            # other's context (wrong images, then SIGSEGV in getCameraImage). So a robot that may
            # render with EGL closes its world before it builds the next; tiny worlds are cached.
            keep = WORLDS_PER_ROBOT - 1 if self.config.render.renderer == "tiny" else 0
            self._worlds.pop(key, None)
            while len(self._worlds) > keep:
                _, old = self._worlds.popitem(last=False)
                old.close()
            world = World(loaded.house, self.config)
            self._worlds[key] = world
        self._worlds.move_to_end(key)
        return world

    def _target(self, loaded: LoadedHouse, target: str) -> str | None:
        if not target:
            return None
        object_type = resolve_type(target)
        if object_type is None:
            raise HouseError(f"unknown target {target!r}: not an object type or label of the vocabulary", path="$.objects")
        if not (loaded.ground_truth.success_region(object_type) & loaded.ground_truth.reachable()).any():
            raise HouseError(f"target {object_type} has no reachable instance in {loaded.house.house_id}",
                             path="$.objects")
        return object_type

    def _turn_to(self, episode: _Episode, yaw_deg: float) -> None:
        turn = abs((yaw_deg - episode.yaw_deg + 180.0) % 360.0 - 180.0)
        episode.time_s += turn / self.config.turn_speed_dps
        episode.yaw_deg = yaw_deg % 360.0

    def _render_views(self, x: float, z: float, episode_id: str, viewpoint: int, time_s: float) -> ViewsMessage:
        assert self._loaded is not None
        world = self._world_for(self._loaded)
        render = self.config.render
        labels = {obj.instance_id: obj.object_type for obj in self._loaded.house.objects}
        views = []
        for index in range(render.views):
            heading = index * 360.0 / render.views
            frame = world.render(x, z, heading)
            present = np.unique(frame.instances)
            views.append(View(
                index=index, heading_deg=heading, intrinsics=world.intrinsics,
                camera_to_world=[float(v) for v in frame.camera_to_world.ravel()],
                rgb=imaging.encode_rgb(frame.rgb, render.rgb_format),
                depth=imaging.encode_depth(frame.depth_m),
                instances=imaging.encode_instances(frame.instances),
                instance_labels={int(i): labels[int(i)] for i in present if i != 0},
            ))
        pose = RobotPose(x=x, z=z, yaw_deg=self._episode.yaw_deg if self._episode else 0.0)
        return ViewsMessage(robot_id=self.robot_id, episode_id=episode_id, viewpoint=viewpoint, pose=pose,
                            time_s=time_s, views=views)


def _back_off(plan, start: np.ndarray, direction: np.ndarray, contact_m: float) -> float:
    """Distance along the segment to stop at: before the contact and strictly free."""
    back = BACKOFF_M
    while True:
        stop = max(contact_m - back, 0.0)
        if stop == 0.0 or plan.is_free(*(start + direction * stop)):
            return stop
        back *= 2
