"""The "stood within success distance, drove on" measure (issue 13; lgr_eval.measures.near_target)."""

from __future__ import annotations

import asyncio

import numpy as np

from types import SimpleNamespace

from lgr_common.messages import EpisodeSpec, RobotPose
from lgr_common.messages.sensing import Intrinsics

from lgr_eval.measures.near_target import (CAUSES, SIGHTS, NearTracker, box_points, cause, near_markdown, sight,
                                            summarise_near)
from lgr_eval.results.report import summary_markdown
from lgr_eval.episodes.runner import run_task
from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask
from lgr_eval.episodes.sets import HOUSES_DIR


def test_tracker_takes_the_first_near_viewpoint_and_the_path_after_it():
    asked = []
    tracker = NearTracker(success_distance_m=1.0)
    tracker.viewpoint(0, 3.0, 0.0, lambda: asked.append(0) or "not_visible")  # too far: not asked
    tracker.viewpoint(1, 0.6, 4.0, lambda: asked.append(1) or ("not_visible", "occluded"))
    tracker.moved(0.9)  # still inside the success region
    assert not tracker.left_near
    tracker.viewpoint(2, 0.2, 5.0, lambda: asked.append(2) or "confirmed")  # not the first: not asked
    tracker.moved(2.5)
    assert asked == [1]
    assert tracker.measures(10.5) == {"near_viewpoint": 1, "near_cause": "not_visible", "near_sight": "occluded",
                                      "left_near": True, "driven_after_near_m": 6.5}
    assert NearTracker(1.0).measures(3.0) == {"near_viewpoint": None, "near_cause": None, "near_sight": None,
                                              "left_near": False, "driven_after_near_m": None}
    assert [cause(10, True, 5, 50, 2), cause(60, False, 0, 50, 2), cause(60, True, 1, 50, 2),
            cause(60, True, 2, 50, 2)] == list(CAUSES)

    def record(policy, near, left, cause_, success=False, sight_=None):
        return EpisodeRecord(house="h", episode="e", policy=policy, target="toilet", success=success, spl=0.0,
                             path_length_m=9.0, shortest_path_m=4.0, viewpoints=3, ranker_calls=0, wall_s=0.0,
                             soft_spl=0.0, distance_to_success_m=1.0, stop_reason="budget_distance", target_seen=False,
                             bumps=0, near_viewpoint=near, near_cause=cause_, near_sight=sight_, left_near=left,
                             driven_after_near_m=None if near is None else 7.0)

    records = [record("random", 1, True, "not_visible", success=True, sight_="out_of_frame"),
               record("random", 2, False, "confirmed"),
               record("random", None, False, None), record("lgr", None, None, None)]  # lgr: services mode
    summary = summarise_near(records)
    assert list(summary) == ["random"]
    assert summary["random"] | {} == {"measured": 3, "stood_near": 2, "left_near": 1, "driven_after_m": 7.0,
                                      "success_after_leaving": 1, "not_visible": 1, "not_detected": 0,
                                      "unconfirmed": 0, "confirmed": 0, "out_of_frame": 1, "occluded": 0,
                                      "in_sight": 0}
    assert "| random | 3 | 2 | 1 | 7.0 | 1 | 1 | 0 | 0 | 0 | 1 | 0 | 0 |" in near_markdown(summary)
    assert "Stood within" not in summary_markdown({"h": {}}, {}, None, summarise_near(records[3:]))


def test_sight_tells_below_the_view_from_behind_something():
    """A camera 0.88 m up looking along +z with a 45 x 34 degree view: a 0.4 m box 0.8 m ahead
    is below the view; a tall box 3 m ahead is in it (hidden when none of its pixels shows)."""
    k = Intrinsics.from_hfov(320, 240, 45.0, depth_min_m=0.1, depth_max_m=10.0)
    view = SimpleNamespace(intrinsics=k, camera_to_world=[1, 0, 0, 0, 0, -1, 0, 0.88, 0, 0, 1, 0, 0, 0, 0, 1])

    def box(z: float, height: float):
        return box_points((0.0, height / 2, z), (0.4, height, 0.4),
                          np.array([[-0.2, z - 0.2], [0.2, z - 0.2], [0.2, z + 0.2], [-0.2, z + 0.2]]))

    assert sight([view], box(0.8, 0.4), 0) == "out_of_frame"
    assert sight([view], box(-3.0, 1.5), 0) == "out_of_frame"  # behind the camera
    assert sight([view], box(3.0, 1.5), 0) == "occluded"
    assert sight([view], box(3.0, 1.5), 10) == "in_sight"  # a few pixels show


def test_an_episode_started_by_the_target_is_measured_from_ground_truth(monkeypatch):
    """A real in-process episode whose start lies inside the bed's success region: in the kitchen,
    the bed behind the wall (the success distance is straight-line)."""
    monkeypatch.setenv("LGR_SIM_RENDERER", "tiny")
    monkeypatch.setenv("LGR_SIM_MESHES", "false")
    from lgr_simulator.settings import SimulatorSettings
    from lgr_simulator.simulator import Simulator

    from lgr_eval.episodes.plan import house_ref
    from lgr_eval.backends.inprocess import InProcessStack

    ref = house_ref(HOUSES_DIR / "procthor_4room_mq1.json", inline=False)
    simulator = Simulator("sampler", SimulatorSettings.load().config())
    try:
        simulator.load_house(ref)
        truth = simulator.ground_truth
        region = truth.success_region("Bed") & truth.reachable()
        cells = np.argwhere(region)
        x, z = truth.frame.to_world(*(int(v) for v in cells[len(cells) // 2]))
    finally:
        simulator.close()
    spec = EpisodeSpec(house_id=ref.house_id, index=0, episode_id="near-e0", start=RobotPose(x=x, z=z, yaw_deg=0.0),
                       target="bed", target_type="Bed", shortest_path_m=1.0)

    async def run() -> EpisodeRecord:
        robot = InProcessStack().robot("near0")
        try:
            return await run_task(robot, EpisodeTask(spec, ref, "random@shuffled", 0, max_viewpoints=3))
        finally:
            await robot.aclose()

    record = asyncio.run(run())
    assert record.error is None
    assert record.near_viewpoint == 0 and record.near_cause in CAUSES
    assert (record.near_sight in SIGHTS) == (record.near_cause == "not_visible")
    assert (record.near_cause, record.near_sight) == ("not_visible", "occluded")
    assert record.driven_after_near_m == record.path_length_m  # near before the first metre
    ended_outside = record.distance_to_success_m > 0
    assert record.left_near or not ended_outside
