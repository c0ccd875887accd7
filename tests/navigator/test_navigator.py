"""Subgoal bookkeeping of the navigator core: hysteresis, oscillation, progress, target goals."""

from __future__ import annotations

import math

from lgr_common.messages import RobotPose
from lgr_navigator.config import NavigatorConfig
from lgr_navigator.navigator import Navigator, policy_rng, truncate
from lgr_navigator.policies import make_policy

from tests.navigator.navigator_world import RES, frontier, map_state, room, target

POSE = RobotPose(x=2.0, z=2.0)


def navigator(policy: str = "nearest", **config) -> Navigator:
    cfg = NavigatorConfig(**config)
    return Navigator(cfg, make_policy(policy, cfg), "toilet", "ep")


def chosen(nav: Navigator, frontiers, vp: int = 0) -> int | None:
    decision = nav.decide(map_state(room(), POSE, viewpoint=vp, frontiers=frontiers), POSE)
    return decision.subgoal.frontier_id if decision.subgoal else None


def test_hysteresis_keeps_the_subgoal_against_a_slightly_better_one() -> None:
    nav = navigator("nearest", hysteresis=0.25)
    a = frontier(1, (20, 35))  # 1.5 m east of the robot
    assert chosen(nav, [a]) == 1
    slightly_nearer = frontier(2, (20, 7))  # 1.3 m west: less than 25 % better
    assert chosen(nav, [a, slightly_nearer], 1) == 1
    much_nearer = frontier(3, (20, 14))  # 0.6 m
    assert chosen(nav, [a, slightly_nearer, much_nearer], 2) == 3


def test_oscillating_between_two_frontiers_abandons_the_one_returned_to() -> None:
    nav = navigator("lgr-fused", hysteresis=0.0, oscillation_limit=1)
    east, west = (20, 35), (20, 5)
    abandoned = []
    picks = []
    for vp in range(6):
        # Scores flip each viewpoint, so the argmax alternates A, B, A, B, ...
        a = frontier(1, east, score=1.0 if vp % 2 == 0 else 0.1)
        b = frontier(2, west, score=0.1 if vp % 2 == 0 else 1.0)
        decision = nav.decide(map_state(room(), POSE, viewpoint=vp, frontiers=[a, b]), POSE)
        picks.append(decision.subgoal.frontier_id)
        abandoned += decision.unreachable
    assert picks[:3] == [1, 2, 1]
    assert abandoned == [1] and picks[-1] == 2  # the second return to A was refused


def test_no_progress_over_the_window_abandons_the_subgoal() -> None:
    nav = navigator("nearest", progress_window_m=2.0)
    a = frontier(1, (20, 35))
    assert chosen(nav, [a]) == 1
    nav.drove(1.5)
    assert chosen(nav, [a], 1) == 1
    nav.drove(1.0)  # 2.5 m driven, still as far as ever
    decision = nav.decide(map_state(room(), POSE, viewpoint=2, frontiers=[a]), POSE)
    assert decision.unreachable == [1] and decision.subgoal.kind == "lookout"  # no frontier left


def test_without_frontiers_it_looks_again_from_the_nearest_place_away_from_its_viewpoints() -> None:
    nav = navigator("random", lookout_spacing_m=1.5)
    first = nav.decide(map_state(room(), POSE), POSE)
    assert first.stop is None and first.subgoal.kind == "lookout" and first.subgoal.frontier_id is None
    goal = first.subgoal.goal_xz
    assert 1.5 <= math.dist(goal, (2.0, 2.0)) <= 1.5 + 2 * RES  # the nearest such place
    there = RobotPose(x=goal[0], z=goal[1])
    second = nav.decide(map_state(room(), there, viewpoint=1), there)
    for looked in ((2.0, 2.0), goal):
        assert math.dist(second.subgoal.goal_xz, looked) >= 1.5
    # Off, or when every reachable place is that close to a viewpoint: the episode stops.
    assert navigator("random", lookout_spacing_m=None).decide(map_state(room(), POSE), POSE).stop == "no_frontier"
    assert navigator("random", lookout_spacing_m=5.0).decide(map_state(room(), POSE), POSE).stop == "no_frontier"


def test_target_goal_is_the_nearest_cell_within_the_success_distance() -> None:
    nav = navigator()
    state = map_state(room(), POSE, objects=[target("toilet", 3.6, 2.0)])
    decision = nav.decide(state, POSE)
    goal = decision.subgoal.goal_xz
    assert decision.subgoal.kind == "target" and nav.target_seen
    radius = NavigatorConfig().success_distance_m - NavigatorConfig().target_margin_m
    assert math.dist(goal, (3.6, 2.0)) <= radius
    assert math.dist(goal, (2.0, 2.0)) <= (3.6 - 2.0) - radius + RES * 1.5


FAR = RobotPose(x=0.5, z=2.0)


def test_a_single_detection_is_looked_at_again_and_dismissed_when_never_seen_again() -> None:
    nav = navigator(target_min_detections=2, verify_distances_m=(2.0, 1.2))
    frontiers = [frontier(1, (5, 5))]
    once = [target("toilet", 3.6, 2.0, count=1)]
    decision = nav.decide(map_state(room(), FAR, frontiers=frontiers, objects=once), FAR)
    assert decision.subgoal.kind == "verify" and nav.target_seen
    assert 1.8 <= math.dist(decision.subgoal.goal_xz, (3.6, 2.0)) <= 2.0
    # Not detected again from 2 m: a second look from 1.2 m.
    there = RobotPose(x=decision.subgoal.goal_xz[0], z=decision.subgoal.goal_xz[1])
    decision = nav.decide(map_state(room(), there, viewpoint=1, frontiers=frontiers, objects=once), there)
    assert decision.subgoal.kind == "verify" and not nav.dismissed
    assert 1.0 <= math.dist(decision.subgoal.goal_xz, (3.6, 2.0)) <= 1.2
    # Missed again: dismissed, exploration goes on.
    closer = RobotPose(x=decision.subgoal.goal_xz[0], z=decision.subgoal.goal_xz[1])
    decision = nav.decide(map_state(room(), closer, viewpoint=2, frontiers=frontiers, objects=once), closer)
    assert decision.subgoal.kind == "frontier" and nav.dismissed == [(3.6, 2.0)]


def test_a_target_seen_again_is_confirmed_and_driven_to() -> None:
    nav = navigator(target_min_detections=2)
    decision = nav.decide(map_state(room(), FAR, objects=[target("toilet", 3.6, 2.0, count=1)]), FAR)
    there = RobotPose(x=decision.subgoal.goal_xz[0], z=decision.subgoal.goal_xz[1])
    twice = [target("toilet", 3.55, 2.05, count=2)]
    decision = nav.decide(map_state(room(), there, viewpoint=1, objects=twice), there)
    assert decision.subgoal.kind == "target" and not nav.dismissed
    # Within the verification distance already: believed at once.
    near = navigator(target_min_detections=2)
    close = RobotPose(x=2.2, z=2.0)
    assert near.decide(map_state(room(), close, objects=[target("toilet", 3.6, 2.0, count=1)]), close).subgoal.kind \
        == "target"


def test_unreachable_target_is_approached_through_the_best_frontier() -> None:
    grid = room()
    grid[:, 30] = 2  # the target lies behind a wall, past the unknown
    nav = navigator()
    near_target, away = frontier(1, (20, 26)), frontier(2, (20, 3))
    state = map_state(grid, POSE, frontiers=[near_target, away], objects=[target("toilet", 3.6, 2.0)])
    decision = nav.decide(state, POSE)
    assert decision.subgoal.kind == "approach" and decision.subgoal.frontier_id == 1


def test_policy_rng_depends_on_seed_episode_and_viewpoint_only() -> None:
    draw = lambda *a: policy_rng(*a).integers(1 << 30)  # noqa: E731
    assert draw(0, "ep", 3) == draw(0, "ep", 3)
    assert len({draw(0, "ep", 3), draw(1, "ep", 3), draw(0, "ep2", 3), draw(0, "ep", 4)}) == 4


def test_truncate_cuts_a_polyline_at_a_length() -> None:
    points = [(1.0, 0.0), (1.0, 2.0)]
    assert truncate(points, (0.0, 0.0), 10.0) == points
    cut = truncate(points, (0.0, 0.0), 2.0)
    assert cut == [(1.0, 0.0), (1.0, 1.0)]
    assert truncate(points, (0.0, 0.0), 0.0) == []


def test_reached_is_a_question_and_arrived_is_done_with_the_frontier() -> None:
    nav = navigator("nearest")
    a, b = frontier(1, (20, 35)), frontier(2, (20, 5))
    subgoal = nav.decide(map_state(room(), POSE, viewpoint=0, frontiers=[a, b]), POSE).subgoal
    assert subgoal is not None and subgoal.frontier_id == 1
    there = RobotPose(x=subgoal.goal_xz[0], z=subgoal.goal_xz[1])
    assert nav.reached(subgoal, there) and nav.reached(subgoal, there)
    assert 1 not in nav.commitment.excluded and nav.commitment.current is not None
    nav.arrived(subgoal)
    assert 1 in nav.commitment.excluded and nav.commitment.current is None
    assert chosen(nav, [a, b], 1) == 2
