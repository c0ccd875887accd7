"""A capture through the bridge gives the views the simulator itself would give at the same
poses: from a mock rmw_zenoh robot streaming bgr8 colour and 32FC1 depth (the other encodings
than the episode test's), turned with /cmd_vel to the 8 headings."""

from __future__ import annotations

import asyncio
import json

import numpy as np
from lgr_common import imaging
from lgr_common.geometry import angle_diff_deg
from lgr_common.messages import CaptureCommand, Intrinsics
from lgr_common.metrics import Counters

from lgr_ros2_bridge.bridge import Bridge
from lgr_ros2_bridge.robot import RobotLink
from lgr_ros2_bridge.settings import Ros2BridgeSettings

from tests.conftest import HOUSES, free_port
from tests.ros2_bridge.mock_robot import MockRobot
from tests.ros2_bridge.test_episode import near_episode

HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"


async def test_views_through_the_bridge_are_the_simulators_views() -> None:
    house = json.loads(HOUSE.read_text())
    start = near_episode(house).start
    port = free_port()
    robot = await asyncio.to_thread(lambda: MockRobot(port, house, start, depth_encoding="32FC1", rgb_encoding="bgr8"))
    settings = Ros2BridgeSettings.load(
        ros2_connect=[f"tcp/127.0.0.1:{port}"], ros2_instances_topic="/camera/instances",
        ros2_instance_labels_topic="/camera/instance_labels", ros2_turn_speed_dps=720.0, ros2_settle_s=0.05,
        ros2_rgb_format="png")
    link = RobotLink(settings, Counters())
    try:
        bridge = Bridge("robot0", link, settings, link.counters)
        for _ in range(200):
            if link.latest_pose() is not None and link.camera_info() is not None and link.labels:
                break
            await asyncio.sleep(0.05)
        result, views = await bridge.capture(CaptureCommand(episode_id="e", viewpoint=0))
        assert result.ok, result.error
        assert [v.index for v in views.views] == list(range(8))
        for view in views.views:
            # the measured heading: near its index's (how near depends on the loop's latency on this machine)
            assert abs(angle_diff_deg(view.heading_deg, view.index * 45.0)) < 22.5
            assert view.intrinsics == Intrinsics.from_hfov(160, 120, 45.0)
            x, z = view.camera_to_world[3], view.camera_to_world[11]
            truth = await asyncio.to_thread(robot.sim.render, x, z, view.heading_deg)
            assert np.allclose(np.asarray(view.camera_to_world).reshape(4, 4), truth.camera_to_world, atol=1e-9)
            assert np.array_equal(imaging.decode_rgb(view.rgb), truth.rgb)  # bgr8 back to RGB
            depth = imaging.decode_depth(view.depth)
            assert np.array_equal(np.isnan(depth), np.isnan(truth.depth_m))
            assert np.nanmax(np.abs(depth - truth.depth_m)) <= 0.0005 + 1e-6  # 32FC1 metres, to the millimetre
            ids = imaging.decode_instances(view.instances)
            assert np.array_equal(ids, truth.instances)
            assert set(view.instance_labels) == set(np.unique(ids).tolist()) - {0}
        assert link.counters.total("ros2_dropped") == 0
    finally:
        link.close()
        await asyncio.to_thread(robot.close)
