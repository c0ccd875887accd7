"""One ObjectNav episode driven end to end through the bridge and a mock rmw_zenoh robot.

    navigator --sim/capture, sim/move--> bridge ==Zenoh (rmw_zenoh keys, attachments, tokens)==> mock robot
    perception, mapper <--views, pose--- bridge <==camera, /odom, Nav2 status===================
    mapper --map--> bridge ==/lgr/map (OccupancyGrid, transient local), /goal_pose=============> mock robot

LGR's services run unchanged in this process on a LoopbackBus (as `lgr eval --mode inprocess`
wires them, minus the simulator: the bridge answers its commands); the robot side is real Zenoh
on loopback, the bridge in client mode to the mock's router, as it would be to `rmw_zenohd`.
The ranker is an OpenAI-style backend on a closed port (the mapper scores neutrally), so no
language model loads; the policy is `nearest`.
"""

from __future__ import annotations

import asyncio
import json
import math

import httpx
import pytest
import zenoh
import zenoh.ext
from lgr_common import keys
from lgr_common.bus import Loopback, LoopbackBus
from lgr_common.messages import EpisodesQuery, HouseRef, JudgeQuery, NavigateCommand, NavigateResult
from lgr_common.metrics import Counters
from lgr_common.service import ServiceContext
from lgr_simulator import Simulator

from lgr_ros2_bridge import service as bridge_service
from lgr_ros2_bridge.rmw import Entity
from lgr_ros2_bridge.settings import Ros2BridgeSettings

from tests.conftest import HOUSES, free_port
from tests.ros2_bridge.mock_robot import MockRobot, key_of

HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"
ROBOT = "robot0"


@pytest.fixture
def quiet_ranker(monkeypatch):
    for key, value in {"LGR_RANKER_BACKEND": "openai", "LGR_RANKER_BASE_URL": f"http://127.0.0.1:{free_port()}",
                       "LGR_RANKER_API_KEY": "none", "LGR_RANKER_RETRIES": "0", "LGR_SIM_RENDERER": "tiny",
                       "LGR_SIM_MESHES": "false"}.items():
        monkeypatch.setenv(key, value)


def near_episode(house: dict):
    """The sampled episode with the shortest geodesic start-to-target distance (a short test)."""
    simulator = Simulator("probe")
    try:
        episodes = simulator.episodes(EpisodesQuery(house=HouseRef(house_id="mq8", house=house), count=12, seed=3))
    finally:
        simulator.close()
    assert episodes.ok, episodes.error
    return min(episodes.episodes, key=lambda e: e.shortest_path_m)


def bridge_settings(port: int, **more) -> Ros2BridgeSettings:
    """The mock robot answers as fast as the machine lets it: the bridge's waits are long here
    (under load a goal was once accepted later than the default 10 s and the episode ended)."""
    return Ros2BridgeSettings.load(
        robot_id=ROBOT, ros2_connect=[f"tcp/127.0.0.1:{port}"], ros2_instances_topic="/camera/instances",
        ros2_instance_labels_topic="/camera/instance_labels", ros2_turn_speed_dps=720.0, ros2_settle_s=0.05,
        ros2_rgb_format="png", **{"ros2_accept_timeout_s": 60.0, "ros2_frame_timeout_s": 30.0, **more})


async def lgr_stack(network: Loopback, contexts: list[ServiceContext]):
    """Perception, the ranker's app, the mapper and the navigator on `network` (their own mains)."""
    from lgr_mapper import service as mapper_service
    from lgr_mapper.settings import MapperSettings
    from lgr_navigator import service as navigator_service
    from lgr_navigator.settings import NavigatorSettings
    from lgr_perception import service as perception_service
    from lgr_perception.detector import build_detector
    from lgr_perception.settings import PerceptionSettings
    from lgr_ranker.api import create_app
    from lgr_ranker.settings import RankerSettings

    def context(name: str, settings) -> ServiceContext:
        counters = Counters()
        ctx = ServiceContext(name=name, settings=settings, bus=LoopbackBus(network, counters), counters=counters,
                             stop=asyncio.Event())
        contexts.append(ctx)
        return ctx

    perception = PerceptionSettings.load()
    perception_service.start(context("perception", perception), build_detector(perception.config()))
    ranker_settings = RankerSettings.load(redis_url=None)
    app = create_app(ranker_settings)
    lifespan = app.router.lifespan_context(app)
    await lifespan.__aenter__()
    mapper = MapperSettings.load(redis_url=None, mapper_http_port=None)
    await mapper_service.main(context("mapper", mapper), ranker_transport=httpx.ASGITransport(app=app))
    await navigator_service.main(context("navigator", NavigatorSettings.load()))
    return lifespan


async def test_an_episode_through_the_bridge_and_a_mock_rmw_zenoh_robot(quiet_ranker) -> None:
    house = json.loads(HOUSE.read_text())
    episode = near_episode(house)
    port = free_port()
    robot = await asyncio.to_thread(lambda: MockRobot(port, house, episode.start, target=episode.target_type))
    network, contexts = Loopback(), []
    lifespan = None
    try:
        lifespan = await lgr_stack(network, contexts)
        settings = bridge_settings(port)
        counters = Counters()
        ctx = ServiceContext(name="ros2-bridge", settings=settings, bus=LoopbackBus(network, counters),
                             counters=counters, stop=asyncio.Event())
        contexts.append(ctx)
        bridge = bridge_service.start(ctx, settings)
        evaluator = LoopbackBus(network)
        for _ in range(200):  # the first odometry and camera frames
            if bridge.link.latest_pose() is not None and bridge.link.camera_info() is not None:
                break
            await asyncio.sleep(0.05)

        result = await evaluator.query(
            keys.navigator("run", ROBOT),
            NavigateCommand(episode_id="ros2-episode", target=episode.target, policy="nearest", max_viewpoints=15),
            NavigateResult, timeout_s=240)

        # -- LGR found the target by driving Nav2 -------------------------------------------------------
        judged = robot.sim.judge(JudgeQuery(episode_id="mock"))
        assert result.error is None, result.error
        assert result.stop_reason == "target_reached", result
        assert judged.success, (judged, result)
        assert result.viewpoints >= 1 and robot.counts.goals >= 1
        assert counters.total("ros2_captures") == result.viewpoints
        assert counters.get("ros2_goal_outcomes", outcome="succeeded") >= 1
        # the bridge's distance is the robot's own (odometry), the mock's Nav2 drove it
        assert math.isclose(result.path_length_m, robot.path_m, rel_tol=0.05, abs_tol=0.05)

        # -- every sample the bridge sent passed the robot's rmw_zenoh rules --------------------------
        assert robot.counts.dropped_no_attachment == 0
        assert robot.unknown_senders() == {}  # every gid is that of the bridge's publisher token on the topic
        assert set(robot.senders) == {"/cmd_vel", "/goal_pose", "/lgr/map"}
        assert robot.counts.received.get("/goal_pose", 0) == robot.counts.goals
        assert robot.counts.received.get("/cmd_vel", 0) > 0
        assert robot.counts.maps >= 1
        grid = robot.maps[-1]
        assert grid.header.frame_id == "map" and set(grid.data.tolist()) <= {-1, 0, 100} and 0 in grid.data
        # nothing the robot sent was dropped by the bridge
        assert counters.total("ros2_dropped") == 0, ctx.counters.snapshot()

        # -- the bridge is in the ROS graph: its node and endpoints, as rmw_zenoh parses them -------------
        tokens = {t.topic: t for t in robot.tokens_of("lgr_bridge") if t.topic}
        assert any(t.kind == "NN" for t in robot.tokens_of("lgr_bridge"))
        assert tokens["/lgr/map"].kind == "MP" and tokens["/lgr/map"].qos == ":1:,1:,:,:,,"
        assert tokens["/goal_pose"].kind == "MP" and tokens["/camera/color/image_raw"].kind == "MS"
        assert tokens["/navigate_to_pose/_action/status"].type_name == "action_msgs::msg::dds_::GoalStatusArray_"
        for token in bridge.link.tokens:
            assert Entity.parse(token).key() == token

        # -- /lgr/map is transient local: a subscriber that joins now (RViz2 opening) still gets it ------
        late: list[zenoh.Sample] = []
        subscriber = zenoh.ext.declare_advanced_subscriber(
            robot.session, key_of(0, "/lgr/map", "nav_msgs/msg/OccupancyGrid"), late.append,
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1))
        for _ in range(100):
            if late:
                break
            await asyncio.sleep(0.05)
        subscriber.undeclare()
        assert late and late[0].attachment is not None
    finally:
        for ctx in reversed(contexts):
            ctx.stop.set()
            await ctx._close()
            ctx.bus.close()
        if lifespan is not None:
            await lifespan.__aexit__(None, None, None)
        await asyncio.to_thread(robot.close)
