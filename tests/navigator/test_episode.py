"""The episode loop on a tiny grid world with fake simulator and mapper ports."""

from __future__ import annotations

import math

import numpy as np

from lgr_common.errors import QueryTimeout
from lgr_common.messages import CellState, NavigateCommand, RobotPose
from lgr_navigator.config import NavigatorConfig
from lgr_navigator.episode import run_episode

from tests.navigator.navigator_world import FakeMapper, FakeSim, frontier, map_state, room, target

CONFIG = NavigatorConfig()


def command(policy: str = "nearest", **kw) -> NavigateCommand:
    return NavigateCommand(episode_id="ep", target="toilet", policy=policy, **kw)


def segments_clear_of(moves, point, radius):
    """Whether every commanded segment stays `radius` away from `point`."""
    for move in moves:
        for (x0, z0), (x1, z1) in zip(move.waypoints[:-1], move.waypoints[1:]):
            for t in np.linspace(0, 1, 50):
                if math.dist((x0 + t * (x1 - x0), z0 + t * (z1 - z0)), point) < radius:
                    return False
    return True


async def test_bumper_stop_leads_to_a_replan_around_the_contact() -> None:
    grid = room()
    truth = grid.copy()
    truth[16:24, 18:22] = CellState.OCCUPIED  # a box the map does not show, across the straight line
    sim = FakeSim(truth, RobotPose(x=0.5, z=2.0, yaw_deg=90))
    objects = [target("toilet", 3.6, 2.0)]
    mapper = FakeMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp, objects=objects))
    result = await run_episode(command(), sim, mapper, CONFIG)
    assert result.ok and result.stop_reason == "target_reached" and result.target_seen
    assert result.bumps >= 1
    first, second = sim.moves[0], sim.moves[1]
    assert first.waypoints != second.waypoints
    # The replan starts where the bumper stopped the robot, not from the start.
    assert math.dist(first.waypoints[0], second.waypoints[0]) > 0.05
    assert math.dist((sim.pose.x, sim.pose.z), (3.6, 2.0)) <= CONFIG.success_distance_m
    assert result.path_length_m == sim.driven_m
    assert result.trajectory[0] == (0.5, 2.0) and result.trajectory[-1] == (sim.pose.x, sim.pose.z)


async def test_target_already_within_reach_stops_without_driving() -> None:
    grid = room()
    sim = FakeSim(grid, RobotPose(x=2.0, z=2.0))
    mapper = FakeMapper(sim, lambda vp, pose, _: map_state(grid, pose, objects=[target("Toilet ", 2.5, 2.0)]))
    result = await run_episode(command(), sim, mapper, CONFIG)
    assert result.stop_reason == "target_reached" and result.path_length_m == 0 and sim.moves == []


async def test_no_frontier_and_no_target_ends_the_episode() -> None:
    grid = room()
    sim = FakeSim(grid, RobotPose(x=2.0, z=2.0))
    mapper = FakeMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp))
    result = await run_episode(command("random"), sim, mapper, NavigatorConfig(lookout_spacing_m=None))
    assert result.stop_reason == "no_frontier" and result.viewpoints == 1 and not result.target_seen


async def test_without_frontiers_it_looks_again_elsewhere_until_every_place_was_looked_from() -> None:
    grid = room()
    sim = FakeSim(grid, RobotPose(x=2.0, z=2.0))
    mapper = FakeMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp))
    result = await run_episode(command("random"), sim, mapper, CONFIG)
    assert result.stop_reason == "no_frontier" and 2 < result.viewpoints < 40
    assert result.path_length_m > 2 * CONFIG.lookout_spacing_m


async def test_unreachable_frontiers_are_reported_to_the_mapper() -> None:
    grid = room()
    grid[:, 25] = CellState.OCCUPIED  # a wall with no door: the east part cannot be reached
    sim = FakeSim(grid, RobotPose(x=1.0, z=2.0))
    frontiers = [frontier(4, (20, 32), score=1.0), frontier(9, (5, 5))]
    mapper = FakeMapper(sim, lambda vp, pose, unreachable: map_state(
        grid, pose, viewpoint=vp, frontiers=[f for f in frontiers if f.id not in unreachable]))
    no_lookouts = NavigatorConfig(lookout_spacing_m=None)
    result = await run_episode(command("lgr-fused", max_viewpoints=3), sim, mapper, no_lookouts)
    assert mapper.feedbacks[0].target == "toilet" and mapper.feedbacks[0].unreachable == []
    assert mapper.feedbacks[1].unreachable == [4] and mapper.feedbacks[1].target is None
    # It drove to the reachable frontier instead, then had nothing left.
    assert math.dist((sim.pose.x, sim.pose.z), (0.55, 0.55)) <= no_lookouts.goal_tolerance_m
    assert result.stop_reason == "no_frontier"


def far_frontiers(vp: int) -> list:
    """A new frontier at each viewpoint, on alternating sides of the room."""
    return [frontier(100 + vp, (20, 35) if vp % 2 == 0 else (20, 4))]


async def test_distance_budget_ends_the_episode_within_budget() -> None:
    grid = room()
    sim = FakeSim(grid, RobotPose(x=2.0, z=2.0))
    mapper = FakeMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp, frontiers=far_frontiers(vp)))
    result = await run_episode(command(max_distance_m=4.0), sim, mapper, CONFIG)
    assert result.stop_reason == "budget_distance"
    assert 4.0 - 1e-6 <= result.path_length_m <= 4.0 + 1e-6


async def test_viewpoint_budget_ends_the_episode() -> None:
    grid = room()
    sim = FakeSim(grid, RobotPose(x=2.0, z=2.0))
    mapper = FakeMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp, frontiers=far_frontiers(vp)))
    result = await run_episode(command(max_viewpoints=3), sim, mapper, CONFIG)
    assert result.stop_reason == "budget_viewpoints" and result.viewpoints == 3 == sim.captures


async def test_a_boxed_in_robot_is_detected_as_stuck() -> None:
    grid = room()
    truth = grid.copy()
    truth[17:24, 17:24] = CellState.OCCUPIED
    truth[19:22, 19:22] = CellState.FREE  # a cell of free space around the robot, unmapped walls
    sim = FakeSim(truth, RobotPose(x=2.05, z=2.05))
    mapper = FakeMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp, frontiers=far_frontiers(vp)))
    result = await run_episode(command(), sim, mapper, CONFIG)
    assert result.stop_reason == "stuck"
    assert result.viewpoints == CONFIG.stuck_viewpoints and result.bumps >= CONFIG.stuck_viewpoints


async def test_runs_are_reproducible_from_the_seed() -> None:
    grid = room()

    async def trajectory(seed: int) -> list:
        sim = FakeSim(grid, RobotPose(x=2.0, z=2.0))
        frontiers = [frontier(i, cell) for i, cell in enumerate([(5, 5), (5, 34), (34, 5), (34, 34), (20, 35)])]
        mapper = FakeMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp, frontiers=frontiers))
        return (await run_episode(command("random", seed=seed, max_viewpoints=4), sim, mapper, CONFIG)).trajectory

    first = await trajectory(1)
    assert first == await trajectory(1)
    others = [await trajectory(s) for s in (2, 3, 4)]
    assert any(first != other for other in others)


async def test_unknown_policy_is_an_error_result_not_an_exception() -> None:
    sim = FakeSim(room(), RobotPose(x=2.0, z=2.0))
    result = await run_episode(command("teleport"), sim, FakeMapper(sim, None), CONFIG)
    assert result.stop_reason == "error" and result.error is not None and "teleport" in result.error.message
    assert sim.captures == 0


class LosingMapper(FakeMapper):
    """A mapper that restarted and lost viewpoint `lost` `times` times (its map never came)."""

    def __init__(self, sim, build, lost: int, times: int) -> None:
        super().__init__(sim, build)
        self.lost, self.times = lost, times

    async def map_after(self, episode_id: str, viewpoint: int):
        if viewpoint == self.lost and self.times > 0:
            self.times -= 1
            raise QueryTimeout(f"no map of viewpoint {viewpoint}")
        return await super().map_after(episode_id, viewpoint)


async def test_a_lost_viewpoint_is_captured_again() -> None:
    grid = room()
    sim = FakeSim(grid, RobotPose(x=2.0, z=2.0))
    mapper = LosingMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp, frontiers=far_frontiers(vp)),
                          lost=1, times=2)
    result = await run_episode(command(max_viewpoints=3), sim, mapper, CONFIG)
    assert result.ok and result.stop_reason == "budget_viewpoints" and result.viewpoints == 3
    assert sim.captures == 3 + 2  # viewpoint 1 twice more


async def test_a_viewpoint_lost_for_good_ends_the_episode_in_an_error() -> None:
    grid = room()
    sim = FakeSim(grid, RobotPose(x=2.0, z=2.0))
    mapper = LosingMapper(sim, lambda vp, pose, _: map_state(grid, pose, viewpoint=vp, frontiers=far_frontiers(vp)),
                          lost=0, times=CONFIG.map_retries + 1)
    result = await run_episode(command(), sim, mapper, CONFIG)
    assert result.stop_reason == "error" and result.error.code == "timeout"
    assert sim.captures == CONFIG.map_retries + 1
