"""Each subgoal policy picks what it should on a hand-made frontier list."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgr_common.messages import ViewpointRanking
from lgr_navigator.config import NavigatorConfig
from lgr_navigator.policies import POLICIES, ReachableFrontier, PolicyContext, distance_weight, make_policy

from tests.navigator.navigator_world import frontier

CONFIG = NavigatorConfig()
HEADINGS = [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0]


def candidate(fid: int, x: float, z: float, distance: float, score: float = 0.0) -> ReachableFrontier:
    f = frontier(fid, (0, 0), score=score).model_copy(update={"representative_xz": (x, z)})
    return ReachableFrontier(frontier=f, goal=(0, 0), goal_xz=(x, z), distance_m=distance)


def ranking(order: list[int], status: str = "ok") -> ViewpointRanking:
    scores = [0.0] * 8
    for rank, view in enumerate(order, start=1):
        scores[view] = 1.0 / rank
    return ViewpointRanking(viewpoint=0, position=(0.0, 0.0), headings_deg=HEADINGS, ranking=order, scores=scores,
                            status=status)


# Robot (and viewpoint) at the origin; heading 0 faces +z, 90 faces +x.
NORTH = candidate(1, 0.0, 4.0, distance=4.0, score=0.2)      # +z, view 0
EAST = candidate(2, 3.0, 0.0, distance=3.0, score=0.5)       # +x, view 2
SOUTH = candidate(3, 0.0, -1.5, distance=1.5, score=0.0)     # -z, view 4
NORTH_EAST = candidate(4, 3.0, 3.2, distance=4.5, score=1.0)  # view 1
FRONTIERS = [NORTH, EAST, SOUTH, NORTH_EAST]


def context(rank: ViewpointRanking | None = None, seed: int = 0) -> PolicyContext:
    return PolicyContext(ranking=rank, rng=np.random.default_rng(seed))


def test_registry_names_the_four_policies() -> None:
    assert set(POLICIES) == {"random", "nearest", "lgr", "lgr-fused"}
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("greedy", CONFIG)


def test_nearest_picks_the_shortest_path() -> None:
    assert make_policy("nearest", CONFIG).choose(FRONTIERS, context()) is SOUTH


def test_every_policy_returns_none_without_frontiers() -> None:
    for name in POLICIES:
        assert make_policy(name, CONFIG).choose([], context()) is None


def test_random_is_uniform_over_reachable_frontiers_and_seeded() -> None:
    policy = make_policy("random", CONFIG)
    picks = [policy.choose(FRONTIERS, context(seed=s)).frontier.id for s in range(400)]
    counts = np.bincount(picks, minlength=5)[1:]
    assert all(60 < c < 140 for c in counts), counts
    assert [policy.choose(FRONTIERS, context(seed=7)).frontier.id for _ in range(3)] == [picks[7]] * 3


def test_lgr_picks_inside_the_top_ranked_view_sector() -> None:
    policy = make_policy("lgr", CONFIG)
    # View 2 (east) ranked first: only EAST lies in its 45° sector.
    for seed in range(20):
        assert policy.choose(FRONTIERS, context(ranking([2, 0, 1, 3, 4, 5, 6, 7]), seed)) is EAST
    # View 1 (north-east, 22.5°..67.5°): only NORTH_EAST (bearing ~43°).
    assert policy.choose(FRONTIERS, context(ranking([1, 2, 0, 3, 4, 5, 6, 7]))) is NORTH_EAST


def test_lgr_falls_back_to_the_next_ranked_sector_then_to_any_frontier() -> None:
    policy = make_policy("lgr", CONFIG)
    # Top view 6 (west) has no frontier: the second-ranked view 4 (south) decides.
    assert policy.choose(FRONTIERS, context(ranking([6, 4, 0, 1, 2, 3, 5, 7]))) is SOUTH
    # No ranking (or a neutral one): any frontier, like the baseline.
    picked = {policy.choose(FRONTIERS, context(None, s)).frontier.id for s in range(50)}
    assert picked == {1, 2, 3, 4}
    picked = {policy.choose(FRONTIERS, context(ranking([6, 4, 0, 1, 2, 3, 5, 7], "neutral"), s)).frontier.id
              for s in range(50)}
    assert picked == {1, 2, 3, 4}


def test_lgr_chooses_randomly_among_several_frontiers_in_the_sector() -> None:
    a, b = candidate(5, -0.2, 6.0, 6.0), candidate(6, 0.3, 2.0, 2.0)
    policy = make_policy("lgr", CONFIG)
    picked = {policy.choose([a, b, EAST], context(ranking([0, 1, 2, 3, 4, 5, 6, 7]), s)).frontier.id
              for s in range(40)}
    assert picked == {5, 6}


def test_lgr_fused_maximises_weighted_score() -> None:
    policy = make_policy("lgr-fused", CONFIG)
    expected = max(FRONTIERS, key=lambda c: distance_weight(c.distance_m, CONFIG) * (c.frontier.score + 0.05))
    assert policy.choose(FRONTIERS, context()) is expected is NORTH_EAST
    # A much nearer frontier wins over a slightly better-scored far one.
    near = candidate(7, 0.5, 0.5, distance=0.7, score=0.9)
    assert policy.choose([*FRONTIERS, near], context()) is near


def test_lgr_fused_weight_forms_and_scale() -> None:
    inverse = NavigatorConfig(fused_weight="inverse", fused_scale_m=2.0)
    assert distance_weight(0.0, inverse) == 1.0
    assert distance_weight(2.0, inverse) == pytest.approx(0.5)
    assert distance_weight(6.0, CONFIG) == pytest.approx(math.exp(-1.0))
    # With every score 0 the floor makes it the nearest frontier.
    flat = [candidate(i, float(i), 0.0, float(i), 0.0) for i in (3, 1, 2)]
    assert make_policy("lgr-fused", inverse).choose(flat, context()).frontier.id == 1


def test_lgr_fused_explores_and_weighs_knowledge_apart() -> None:
    """U = w(d) · (floor + explore · min(1, cells / 200) + λ · score)."""
    config = NavigatorConfig(fused_explore_weight=0.5, fused_knowledge_weight=2.0)
    policy = make_policy("lgr-fused", config)

    def sized(fid: int, distance: float, score: float, size: int) -> ReachableFrontier:
        c = candidate(fid, distance, 0.0, distance, score)
        return ReachableFrontier(frontier=c.frontier.model_copy(update={"size": size}), goal=c.goal,
                                 goal_xz=c.goal_xz, distance_m=distance)

    wide, known, beyond = sized(1, 3.0, 0.1, 400), sized(2, 3.0, 0.3, 20), sized(3, 3.0, 0.1, 800)
    assert policy.utility(wide) == pytest.approx(math.exp(-0.5) * (0.05 + 0.5 * 1.0 + 2.0 * 0.1))
    assert policy.utility(beyond) == policy.utility(wide)  # the exploration term saturates at 200 cells
    assert policy.utility(known) == pytest.approx(math.exp(-0.5) * (0.05 + 0.5 * 0.1 + 2.0 * 0.3))
    assert policy.choose([wide, known], context()) is wide
    # More knowledge weight: the frontier the ranker believes in wins over the wider one.
    believer = make_policy("lgr-fused", NavigatorConfig(fused_explore_weight=0.5, fused_knowledge_weight=5.0))
    assert believer.choose([wide, known], context()) is known
    # No knowledge weight (with the same exploration): the score is ignored.
    blind = make_policy("lgr-fused", NavigatorConfig(fused_explore_weight=0.5, fused_knowledge_weight=0.0))
    assert blind.utility(known) == pytest.approx(math.exp(-0.5) * (0.05 + 0.05))
    # The default is the paper's rule, S = w(d) · (score + floor).
    assert make_policy("lgr-fused", CONFIG).utility(known) == pytest.approx(math.exp(-0.5) * 0.35)
