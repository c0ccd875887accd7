"""Map-based search first (MRID): the remembered places, the looks that find them empty, and the
episode loop with a memory port (a fake MRID) on the tiny grid world."""

from __future__ import annotations

import math

import numpy as np

from lgr_common.errors import QueryTimeout
from lgr_common.geometry import GridFrame
from lgr_common.messages import (
    AbsenceReport,
    CellState,
    NavigateCommand,
    RecallQuery,
    RecallResult,
    RememberedObject,
    RememberedView,
    RobotPose,
)
from lgr_navigator.config import NavigatorConfig
from lgr_navigator.episode import run_episode
from lgr_navigator.map_search import MapSearch, in_sight, in_sight_from
from lgr_navigator.navigator import Navigator
from lgr_navigator.policies import make_policy

from tests.navigator.navigator_world import RES, FakeMapper, FakeSim, map_state, room, target

CONFIG = NavigatorConfig()


def remembered(object_id: int, x: float, z: float, confidence: float = 0.9,
               camera: tuple[float, float] | None = None) -> RememberedObject:
    evidence = math.log(confidence / (1 - confidence))
    views = [RememberedView(robot_id="robot9", episode_id="old", viewpoint=3, view=2, camera_xz=camera)] if camera else []
    return RememberedObject(id=object_id, label="toilet", position=(x, 0.5, z), extent_m=0.25, first_seen=0,
                            last_seen=0, seen=2, missed=0, evidence=evidence, confidence=confidence, views=views)


def test_places_nearest_first_confident_only_and_at_most_the_attempts():
    places = [remembered(1, 9.0, 1.0), remembered(2, 2.0, 1.0), remembered(3, 1.0, 1.0, confidence=0.6),
              remembered(4, 5.0, 1.0)]
    search = MapSearch.start(NavigatorConfig(memory_attempts=2), places, (0.0, 1.0))
    assert search.active.id == 2 and [p.id for p in search.places] == [4, 1]  # 3 is not confident enough
    search.give_up()
    assert search.active.id == 4
    search.give_up()
    assert not search.searching and search.gave_up == [2, 4]  # two attempts spent


def test_a_place_is_absent_after_two_looks_in_sight_without_the_target():
    search = MapSearch.start(CONFIG, [remembered(7, 5.0, 1.0, camera=(8.0, 1.0))], (0.0, 1.0))
    assert search.lookout_xz == (7.0, 1.0)  # 2 m from the place, towards the camera that saw it
    assert search.look((1.0, 1.0), [], in_sight=True) is None and not search.look_again  # too far
    assert search.look((7.0, 1.2), [target("toilet", 5.3, 1.0)], in_sight=True) is None  # it is there
    assert search.look((7.0, 1.2), [], in_sight=True) is None and search.look_again
    assert search.look((7.0, 1.2), [], in_sight=True) == 7 and not search.searching and search.absent == [7]
    hidden = MapSearch.start(CONFIG, [remembered(8, 5.0, 1.0, camera=(8.0, 1.0))], (0.0, 1.0))
    assert hidden.look((7.0, 1.2), [], in_sight=False) is None  # at the lookout, something in between:
    assert not hidden.searching and hidden.gave_up == [8] and hidden.absent == []  # given up, not reported


def test_in_sight_needs_free_cells_all_the_way():
    grid = np.full((10, 30), CellState.FREE, dtype=np.uint8)
    frame = GridFrame(0.0, 0.0, RES, 10, 30)
    assert in_sight(grid, frame, (0.25, 0.5), (2.5, 0.5), short_m=0.3)
    grid[:, 12] = CellState.OCCUPIED  # a wall at x = 1.2
    assert not in_sight(grid, frame, (0.25, 0.5), (2.5, 0.5), short_m=0.3)
    grid[:, 12] = CellState.UNKNOWN  # never seen: not looked at either
    assert not in_sight(grid, frame, (0.25, 0.5), (2.5, 0.5), short_m=0.3)


def test_in_sight_from_many_eyes_agrees_with_one_at_a_time():
    grid = room(20, 40)
    grid[5:15, 20] = CellState.OCCUPIED  # a wall with gaps above and below
    grid[2, 5:10] = CellState.UNKNOWN
    frame = GridFrame(0.0, 0.0, RES, 20, 40)
    rng = np.random.default_rng(0)
    eyes = np.column_stack([rng.uniform(0.1, 3.9, 200), rng.uniform(0.1, 1.9, 200)])
    many = in_sight_from(grid, frame, eyes, (3.0, 1.0), 0.3)
    assert list(many) == [in_sight(grid, frame, (float(x), float(z)), (3.0, 1.0), 0.3) for x, z in eyes]
    assert many.any() and not many.all()


def test_on_a_known_map_the_lookout_is_the_nearest_cell_in_sight_not_the_camera_side():
    # The camera that saw the place stood beyond it; on a mapped room (the site map) the robot
    # looks from its own side instead of driving round the place.
    grid = room(20, 80)
    navigator = Navigator(CONFIG, make_policy("nearest", CONFIG), "toilet", "ep")
    navigator.remember([remembered(3, 6.0, 1.0, camera=(7.8, 1.0))], (0.5, 1.0))
    pose = RobotPose(x=0.5, z=1.0, yaw_deg=90)
    decision = navigator.decide(map_state(grid, pose), pose)
    assert decision.subgoal.kind == "recall"
    gx, gz = decision.subgoal.goal_xz
    assert gx < 6.0 and CONFIG.memory_look_min_m + 0.25 <= math.dist((gx, gz), (6.0, 1.0)) <= CONFIG.memory_look_m
    assert navigator.map_search.lookout_xz == (gx, gz)
    grid[:, 41] = CellState.OCCUPIED  # a wall between the robot's side and the place: nothing in sight
    hidden = Navigator(CONFIG, make_policy("nearest", CONFIG), "toilet", "ep")
    hidden.remember([remembered(3, 6.0, 1.0, camera=(7.8, 1.0))], (0.5, 1.0))
    assert hidden.decide(map_state(grid, pose), pose).subgoal.kind != "recall"  # unreachable: no sighted cell
    assert hidden.map_search.sighted is None


class FakeMemory:
    def __init__(self, objects, fail: bool = False) -> None:
        self.objects, self.fail = objects, fail
        self.reports: list[AbsenceReport] = []

    async def recall(self, query: RecallQuery) -> RecallResult:
        if self.fail:
            raise QueryTimeout("nobody answers")
        return RecallResult(site=query.site, type=query.type, objects=self.objects, confident=bool(self.objects))

    async def absent(self, report: AbsenceReport) -> RecallResult:
        self.reports.append(report)
        return RecallResult(site=report.site, type=report.type)


def world(toilet: tuple[float, float]):
    """A 2 m x 8 m room, all mapped; the detector sees the toilet within 2.5 m."""
    grid = room(20, 80)
    sim = FakeSim(grid, RobotPose(x=0.5, z=1.0, yaw_deg=90))

    def build(viewpoint, pose, _):
        seen = math.dist((pose.x, pose.z), toilet) <= 2.5
        return map_state(grid, pose, viewpoint=viewpoint, objects=[target("toilet", *toilet)] if seen else [])

    return sim, FakeMapper(sim, build)


def command(site: str | None = "house") -> NavigateCommand:
    return NavigateCommand(episode_id="ep", target="toilet", policy="nearest", site=site)


async def test_a_remembered_target_is_found_by_memory():
    sim, mapper = world((7.0, 1.0))
    memory = FakeMemory([remembered(3, 7.0, 1.0, camera=(5.0, 1.0))])
    result = await run_episode(command(), sim, mapper, CONFIG, memory=memory)
    assert result.stop_reason == "target_reached" and result.found_by == "memory"
    assert result.memory_tries == 1 and result.memory_absent == 0 and memory.reports == []
    assert mapper.feedbacks[0].site == "house"  # the mapper feeds this site's memory
    assert math.dist((sim.pose.x, sim.pose.z), (7.0, 1.0)) <= CONFIG.success_distance_m
    # Without a site, the same world is searched mapless: found by lgr.
    sim, mapper = world((7.0, 1.0))
    alone = await run_episode(command(site=None), sim, mapper, CONFIG, memory=memory)
    assert alone.stop_reason == "target_reached" and alone.found_by == "lgr" and alone.memory_tries == 0
    assert mapper.feedbacks[0].site is None


async def test_a_moved_target_is_reported_absent_and_found_by_lgr():
    sim, mapper = world((0.9, 1.4))  # it moved: now beside the start, not where it was
    memory = FakeMemory([remembered(3, 7.0, 1.0, camera=(5.0, 1.0))])
    sim.pose = RobotPose(x=3.5, z=1.0)
    result = await run_episode(command(), sim, mapper, CONFIG, memory=memory)
    assert result.stop_reason == "target_reached" and result.found_by == "lgr"
    assert result.memory_tries == 1 and result.memory_absent == 1
    [report] = memory.reports
    assert (report.site, report.object_id, report.robot_id, report.episode_id) == ("house", 3, "robot0", "ep")


async def test_a_failing_memory_leaves_the_search_to_lgr():
    sim, mapper = world((7.0, 1.0))
    result = await run_episode(command(), sim, mapper, CONFIG, memory=FakeMemory([], fail=True))
    assert result.ok and result.stop_reason == "target_reached" and result.found_by == "lgr"


async def test_a_lone_detection_elsewhere_waits_until_the_remembered_place_is_checked():
    grid = room(20, 80)
    sim = FakeSim(grid, RobotPose(x=2.0, z=1.0, yaw_deg=90))
    toilet, fake = (7.0, 1.0), target("toilet", 0.6, 1.0, count=1)  # a false positive behind the start
    fake = fake.model_copy(update={"id": 2})

    def build(viewpoint, pose, _):
        objects = [fake] + ([target("toilet", *toilet)] if math.dist((pose.x, pose.z), toilet) <= 2.5 else [])
        return map_state(grid, pose, viewpoint=viewpoint, objects=objects)

    memory = FakeMemory([remembered(3, 7.0, 1.0, camera=(5.0, 1.0))])
    result = await run_episode(command(), sim, FakeMapper(sim, build), CONFIG, memory=memory)
    assert result.stop_reason == "target_reached" and result.found_by == "memory"
    assert math.dist((sim.pose.x, sim.pose.z), toilet) <= CONFIG.success_distance_m
    sim = FakeSim(grid, RobotPose(x=2.0, z=1.0, yaw_deg=90))  # without memory the lone detection wins
    alone = await run_episode(command(site=None), sim, FakeMapper(sim, build), CONFIG)
    assert alone.stop_reason == "target_reached" and math.dist((sim.pose.x, sim.pose.z), (0.6, 1.0)) <= 1.0


async def test_a_target_believed_at_once_is_found_by_the_search_that_ran():
    # Seen once, already nearer than the first verification distance: believed without a second
    # look; the episode still says which search found it (it used to leave found_by empty).
    grid = room(20, 80)
    sim = FakeSim(grid, RobotPose(x=0.5, z=1.0, yaw_deg=90))
    mapper = FakeMapper(sim, lambda viewpoint, pose, _: map_state(
        grid, pose, viewpoint=viewpoint, objects=[target("toilet", 1.9, 1.0, count=1)]))
    result = await run_episode(command(site=None), sim, mapper, CONFIG)
    assert result.stop_reason == "target_reached" and result.found_by == "lgr"
