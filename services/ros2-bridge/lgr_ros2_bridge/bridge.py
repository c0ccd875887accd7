"""What the bridge does with the robot, in LGR's words: a capture (turn in place, one frame per
heading), a move (one goal to Nav2, its outcome read back), the map out to ROS.

    capture(CaptureCommand)  -> (CaptureResult, ViewsMessage)   # what `lgr/{r}/sim/capture` answers
    move(MoveCommand)        -> (MoveResult, PoseMessage)       # what `lgr/{r}/sim/move` answers
    publish_map(MapState)                                      # /lgr/map, transient local

A capture visits the headings 0, 45, ..., 315 (LGR's world headings, as the simulator's views
are) starting from the one nearest the robot's heading and turning one way round, with
`/cmd_vel` rotations closed on the robot's own pose; at each it waits `settle_s`, then takes
the first colour frame stamped after that with a depth frame (and instance frame) of the same
moment and a pose within `max_pose_age_s` of it. A view's heading and camera pose are the
measured ones, not the nominal ones.

A move publishes the last waypoint (facing along the last segment, or `final_yaw_deg`) on
`/goal_pose` (Nav2's bt_navigator sends it to `navigate_to_pose`), waits for a goal that was not
on the status topic before to appear, then for it to end. Nav2 plans its own path around what
its costmaps hold; the bridge reports the distance its pose moved. An aborted or cancelled goal
is a move that fell short (`bumped` false): the navigator captures again and replans.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass

from lgr_common import imaging
from lgr_common.errors import EpisodeError, LgrError, QueryTimeout
from lgr_common.geometry import angle_diff_deg, camera_to_world, heading_of
from lgr_common.messages import (
    CaptureCommand,
    CaptureResult,
    MapState,
    MoveCommand,
    MoveResult,
    PoseMessage,
    RobotPose,
    View,
    ViewsMessage,
)
from lgr_common.metrics import Counters

from lgr_ros2_bridge import codec
from lgr_ros2_bridge.codec import BadInput, Frame
from lgr_ros2_bridge.robot import PoseSample, RobotLink
from lgr_ros2_bridge.settings import Ros2BridgeSettings

log = logging.getLogger(__name__)
POLL_S = 0.005


@dataclass
class EpisodeTrack:
    episode_id: str
    path_length_m: float = 0.0


class Bridge:
    def __init__(self, robot_id: str, link: RobotLink, settings: Ros2BridgeSettings, counters: Counters) -> None:
        self.robot_id, self.link, self.settings, self.counters = robot_id, link, settings, counters
        self.track: EpisodeTrack | None = None
        self._busy = asyncio.Lock()

    # -- episodes -----------------------------------------------------------------------------------
    def _episode(self, episode_id: str) -> EpisodeTrack:
        if self.track is None or self.track.episode_id != episode_id:
            self.track = EpisodeTrack(episode_id)  # a real robot starts an episode wherever it stands
            log.info("episode %s starts where the robot stands", episode_id)
        return self.track

    def _pose_now(self) -> PoseSample:
        pose = self.link.latest_pose()
        if pose is None:
            raise EpisodeError(f"no pose from the robot yet on {self._pose_topic()}")
        return pose

    def _pose_topic(self) -> str:
        return self.link.endpoints["pose"].topic

    # -- capture ------------------------------------------------------------------------------------
    async def capture(self, command: CaptureCommand) -> tuple[CaptureResult, ViewsMessage | None]:
        async with self._busy:
            try:
                track = self._episode(command.episode_id)
                views = await self._capture(track, command.viewpoint)
            except LgrError as exc:
                log.warning("capture %d failed: %s", command.viewpoint, exc.message)
                return CaptureResult(episode_id=command.episode_id, viewpoint=command.viewpoint, error=exc.info()), None
        result = CaptureResult(episode_id=command.episode_id, viewpoint=command.viewpoint, pose=views.pose,
                               views=len(views.views))
        return result, views

    async def _capture(self, track: EpisodeTrack, viewpoint: int) -> ViewsMessage:
        s = self.settings
        start = self._pose_now()
        count = s.ros2_views
        step = 360.0 / count
        first = round((start.heading_deg % 360.0) / step) % count
        views: list[View] = []
        for k in range(count):
            index = (first + k) % count
            await self.turn_to(index * step)
            frame, pose = await self._frame_after_settle()
            views.append(self._view(index, frame, pose))
        views.sort(key=lambda v: v.index)
        end = self._pose_now()
        pose = RobotPose(x=end.x, z=end.z, yaw_deg=end.heading_deg)
        self.counters.inc("ros2_captures")
        return ViewsMessage(robot_id=self.robot_id, episode_id=track.episode_id, viewpoint=viewpoint, pose=pose,
                            time_s=end.stamp_s, views=views)

    async def turn_to(self, heading_deg: float) -> None:
        """Rotate in place with `/cmd_vel` until the heading is within tolerance, then stop."""
        s = self.settings
        period = 1.0 / s.ros2_cmd_rate_hz
        max_rate = math.radians(s.ros2_turn_speed_dps)
        deadline = time.monotonic() + s.ros2_turn_timeout_s
        try:
            while True:
                error = angle_diff_deg(heading_deg, self._pose_now().heading_deg)
                if abs(error) <= s.ros2_turn_tolerance_deg:
                    return
                if time.monotonic() > deadline:
                    raise QueryTimeout(f"the robot did not turn to {heading_deg:.0f} deg within "
                                       f"{s.ros2_turn_timeout_s:g} s (still {error:+.1f} deg off; is "
                                       f"{s.ros2_cmd_vel_topic} driving it?)", heading=heading_deg)
                # Proportional: half the error per command period (so a late odometry or a slow
                # loop overshoots little), at most the turn speed, at least half the tolerance per period.
                rate = min(max_rate, max(math.radians(abs(error)) / (2 * period),
                                         math.radians(s.ros2_turn_tolerance_deg) / (2 * period)))
                # LGR's heading grows clockwise; ROS's yaw counter-clockwise.
                self._spin(-math.copysign(rate, error))
                await asyncio.sleep(period)
        finally:
            self._spin(0.0)

    def _spin(self, angular_z: float) -> None:
        c, s = self.link.codec, self.settings
        if s.ros2_cmd_vel_stamped:
            self.link.publish("cmd_vel", c.twist_stamped(angular_z, s.ros2_base_frame, time.time()))
        else:
            self.link.publish("cmd_vel", c.twist(angular_z))

    async def _frame_after_settle(self) -> tuple[Frame, PoseSample]:
        s = self.settings
        stopped = self._pose_now().stamp_s
        await asyncio.sleep(s.ros2_settle_s)
        after = stopped + s.ros2_settle_s
        deadline = time.monotonic() + s.ros2_frame_timeout_s
        tried: set[float] = set()
        while time.monotonic() < deadline:
            for stamp, payload in self.link.frames("rgb", after):
                if stamp in tried:
                    continue
                found = self._pair(stamp, payload)
                if found is None:
                    continue  # its depth frame has not come yet: look again
                tried.add(stamp)
                frame, pose = found
                if frame is not None and pose is not None:
                    return frame, pose
            await asyncio.sleep(POLL_S)
        raise QueryTimeout(f"no usable camera frame on {s.ros2_rgb_topic} with depth on {s.ros2_depth_topic} within "
                           f"{s.ros2_frame_timeout_s:g} s (see ros2_dropped in the heartbeat)")

    def _pair(self, stamp: float, rgb_payload: bytes) -> tuple[Frame | None, PoseSample | None] | None:
        """The frame of this colour sample with its depth (and instances) and pose; None while a
        partner may still come; (None, None) when it cannot be used (counted)."""
        s, link = self.settings, self.link
        partners = {}
        for role in ("depth", "instances") if "instances" in link.endpoints else ("depth",):
            near = [f for f in link.frames(role, stamp - s.ros2_sync_tolerance_s)
                    if abs(f[0] - stamp) <= s.ros2_sync_tolerance_s]
            if not near:
                return None
            partners[role] = min(near, key=lambda f: abs(f[0] - stamp))[1]
        topic = s.ros2_rgb_topic
        pose = link.pose_at(stamp)
        if pose is None or abs(pose.stamp_s - stamp) > s.ros2_max_pose_age_s:
            age = "no pose" if pose is None else f"nearest pose {abs(pose.stamp_s - stamp):.3f} s away"
            link.drop(topic, "stale_pose", f"frame at {stamp:.3f}: {age} (LGR_ROS2_MAX_POSE_AGE_S="
                                           f"{s.ros2_max_pose_age_s:g})")
            return None, None
        try:
            frame = self.decode_frame(stamp, rgb_payload, partners["depth"], partners.get("instances"))
        except BadInput as exc:
            link.drop(topic, exc.reason, str(exc))
            return None, None
        return frame, pose

    def decode_frame(self, stamp: float, rgb_payload: bytes, depth_payload: bytes,
                     instances_payload: bytes | None = None) -> Frame:
        decode = self.link.codec.decode
        rgb = codec.rgb_array(decode(rgb_payload, codec.IMAGE))
        depth = codec.depth_array(decode(depth_payload, codec.IMAGE))
        instances = codec.id_array(decode(instances_payload, codec.IMAGE)) if instances_payload is not None else None
        for name, image in (("depth", depth), ("instances", instances)):
            if image is not None and image.shape != rgb.shape[:2]:
                raise BadInput("size_mismatch", f"{name} is {image.shape[1]}x{image.shape[0]}, colour "
                                                f"{rgb.shape[1]}x{rgb.shape[0]}: register it to the colour camera")
        return Frame(stamp, rgb, depth, instances)

    def _view(self, index: int, frame: Frame, pose: PoseSample) -> View:
        s = self.settings
        info = self.link.camera_info()
        if info is None:
            raise EpisodeError(f"no camera_info yet on {s.ros2_camera_info_topic}")
        intrinsics = codec.intrinsics(info, s.ros2_depth_min_m, s.ros2_depth_max_m)
        if (intrinsics.width, intrinsics.height) != frame.size:
            self.link.drop(s.ros2_camera_info_topic, "size_mismatch", f"camera_info is {intrinsics.width}x"
                           f"{intrinsics.height}, the image {frame.size[0]}x{frame.size[1]}")
            raise EpisodeError(f"camera_info on {s.ros2_camera_info_topic} does not describe the colour image")
        h = math.radians(pose.heading_deg)
        position = (pose.x + s.ros2_camera_forward_m * math.sin(h), s.ros2_camera_height_m,
                    pose.z + s.ros2_camera_forward_m * math.cos(h))
        labels = {}
        instances = None
        if frame.instances is not None:
            instances = imaging.encode_instances(frame.instances)
            present = {int(i) for i in set(frame.instances.ravel().tolist())} - {0}
            labels = {i: self.link.labels[i] for i in present if i in self.link.labels}
        return View(index=index, heading_deg=pose.heading_deg, intrinsics=intrinsics,
                    camera_to_world=[float(v) for v in camera_to_world(position, pose.heading_deg).ravel()],
                    rgb=imaging.encode_rgb(frame.rgb, s.ros2_rgb_format), depth=imaging.encode_depth(frame.depth_m),
                    instances=instances, instance_labels=labels)

    # -- move ---------------------------------------------------------------------------------------
    async def move(self, command: MoveCommand) -> tuple[MoveResult, PoseMessage | None]:
        async with self._busy:
            try:
                track = self._episode(command.episode_id)
                return await self._move(track, command)
            except LgrError as exc:
                log.warning("move failed: %s", exc.message)
                return MoveResult(episode_id=command.episode_id, error=exc.info()), None

    async def _move(self, track: EpisodeTrack, command: MoveCommand) -> tuple[MoveResult, PoseMessage]:
        s, link = self.settings, self.link
        start = self._pose_now()
        if not command.waypoints:
            return self._moved(track, command, start, start, reached=0)
        x, z = command.waypoints[-1]
        before = command.waypoints[-2] if len(command.waypoints) > 1 else (start.x, start.z)
        heading = command.final_yaw_deg
        if heading is None:
            along = math.dist((x, z), before) > 1e-6
            heading = heading_of(x - before[0], z - before[1]) if along else start.heading_deg
        known = set(link.statuses())
        link.publish("goal", link.codec.pose_stamped(x, z, heading, s.ros2_map_frame, time.time()))
        self.counters.inc("ros2_goals")
        goal = await self._new_goal(known)
        outcome = await self._outcome(goal)
        self.counters.inc("ros2_goal_outcomes", outcome=codec.TERMINAL[outcome])
        end = self._pose_now()
        if outcome != codec.STATUS_SUCCEEDED:
            log.info("Nav2 %s the goal (%.2f, %.2f); the robot stands at (%.2f, %.2f)", codec.TERMINAL[outcome],
                     x, z, end.x, end.z)
        return self._moved(track, command, start, end,
                           reached=len(command.waypoints) if outcome == codec.STATUS_SUCCEEDED else 0)

    async def _new_goal(self, known: set[bytes]) -> bytes:
        deadline = time.monotonic() + self.settings.ros2_accept_timeout_s
        while time.monotonic() < deadline:
            new = [goal for goal in self.link.statuses() if goal not in known]
            if new:
                return new[0]
            await asyncio.sleep(POLL_S)
        raise QueryTimeout(f"no new goal on {self.settings.ros2_goal_status_topic} within "
                           f"{self.settings.ros2_accept_timeout_s:g} s of the goal on {self.settings.ros2_goal_topic} "
                           "(is Nav2's bt_navigator running?)")

    async def _outcome(self, goal: bytes) -> int:
        deadline = time.monotonic() + self.settings.ros2_goal_timeout_s
        while time.monotonic() < deadline:
            status = self.link.statuses().get(goal)
            if status in codec.TERMINAL:
                return status
            await asyncio.sleep(POLL_S)
        raise QueryTimeout(f"Nav2's goal did not end within {self.settings.ros2_goal_timeout_s:g} s")

    def _moved(self, track: EpisodeTrack, command: MoveCommand, start: PoseSample, end: PoseSample,
               reached: int) -> tuple[MoveResult, PoseMessage]:
        path = [start] + self.link.poses_between(start.stamp_s, end.stamp_s) + [end]
        driven = sum(math.dist((a.x, a.z), (b.x, b.z)) for a, b in zip(path, path[1:]))
        track.path_length_m += driven
        pose = RobotPose(x=end.x, z=end.z, yaw_deg=end.heading_deg)
        result = MoveResult(episode_id=command.episode_id, pose=pose, bumped=False, distance_m=driven,
                            path_length_m=track.path_length_m, waypoints_reached=reached)
        message = PoseMessage(robot_id=self.robot_id, episode_id=command.episode_id, pose=pose, time_s=end.stamp_s,
                              path_length_m=track.path_length_m)
        return result, message

    # -- the map out --------------------------------------------------------------------------------
    def publish_map(self, state: MapState) -> None:
        try:
            grid = self.link.codec.occupancy_grid(state, self.settings.ros2_map_frame, time.time())
        except BadInput as exc:
            self.link.drop(self.settings.ros2_map_topic, exc.reason, str(exc))
            return
        self.link.publish("map", grid)
