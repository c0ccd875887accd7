"""MRID's core: the evidence rules of a site memory (seen, looked at and not seen, reported
absent, removed) and the QOM, on views rendered analytically (mapper_scenes)."""

from __future__ import annotations

import numpy as np
import pytest

from lgr_common.geometry import GridFrame
from mapper_scenes import Box, detections_message, room, views_message

from lgr_mapper.mrid.memory import MridConfig, SiteMemory, observation_of, sigmoid
from lgr_mapper.mrid.qom import pool, qom

TOILET = Box(2.8, 3.3, 0.0, 0.8, 1.8, 2.3)
"""A toilet-sized box 2 m in front (+x) of a robot at (1, 2)."""
SEEN_AT = (2.8, 0.5, 2.05)


def observe(memory: SiteMemory, scene, x=1.0, z=2.0, viewpoint=0, seen=True, episode="e1", robot="robot0", time=0.0):
    views = views_message(scene, x, z, episode_id=episode, viewpoint=viewpoint, robot_id=robot)
    detections = detections_message(views, {2: [("toilet", SEEN_AT)]} if seen else {})  # view 2 faces +x
    return memory.observe(observation_of(views, detections, time))


def test_seen_adds_then_strengthens_and_keeps_provenance():
    memory = SiteMemory("house")
    scene = room(6, 4) + [TOILET]
    first = observe(memory, scene, viewpoint=0)
    assert first.added == (0,) and first.strengthened == ()
    second = observe(memory, scene, viewpoint=1, robot="robot1", episode="e2", time=5.0)
    assert second.strengthened == (0,)
    [item] = memory.recall("toilet")
    assert item.seen == 2 and item.missed == 0 and item.evidence == pytest.approx(2 * 0.9)  # hit x score
    assert item.confidence == pytest.approx(sigmoid(1.8))
    assert item.first_seen == 0.0 and item.last_seen == 5.0
    assert [(v.robot_id, v.viewpoint, v.view) for v in item.views] == [("robot0", 0, 2), ("robot1", 1, 2)]
    assert item.position == pytest.approx(SEEN_AT)
    assert memory.recall("Toilet") == memory.recall("toilet")  # a ProcTHOR type names the same label


def test_the_same_viewpoint_counts_once():
    memory = SiteMemory("house")
    scene = room(6, 4) + [TOILET]
    observe(memory, scene, viewpoint=0)
    again = observe(memory, scene, viewpoint=0)
    assert again == type(again)()  # nothing changed
    assert memory.recall("toilet")[0].seen == 1


def test_looked_at_and_not_seen_weakens_then_removes():
    memory = SiteMemory("house")
    scene = room(6, 4) + [TOILET]
    for viewpoint in range(2):
        observe(memory, scene, viewpoint=viewpoint)
    moved = room(6, 4)  # the toilet is gone: its place is seen empty
    update = observe(memory, moved, viewpoint=2, seen=False)
    assert update.weakened == (0,)
    item = memory.recall("toilet")[0]
    assert item.missed == 1 and item.evidence == pytest.approx(1.8 - 1.5)
    update = observe(memory, moved, viewpoint=3, seen=False)
    assert update.removed == (0,) and memory.recall("toilet") == []


def test_no_evidence_from_where_the_place_is_not_seen():
    memory = SiteMemory("house")
    observe(memory, room(6, 4) + [TOILET])
    # Hidden behind a wall between the robot and the place.
    screen = Box(1.8, 1.9, 0.0, 2.6, 0.0, 4.0)
    assert observe(memory, room(6, 4) + [screen], viewpoint=1, seen=False).weakened == ()
    # Too far: the place lies beyond the negative range (3 m) from the camera.
    assert observe(memory, room(9, 4), x=6.5, viewpoint=2, seen=False).weakened == ()
    assert memory.recall("toilet")[0].missed == 0


def test_reported_absent_counts_once_per_viewpoint():
    config = MridConfig()
    memory = SiteMemory("house", config)
    scene = room(6, 4) + [TOILET]
    for viewpoint in range(4):
        observe(memory, scene, viewpoint=viewpoint)
    assert memory.recall("toilet")[0].evidence == pytest.approx(3.6)
    observe(memory, room(6, 4), viewpoint=4, seen=False)  # the views counted one miss
    assert not memory.report_absent(0, "robot0", "e1", 4)  # the report adds only its extra weight
    item = memory.recall("toilet")[0]
    assert item.evidence == pytest.approx(3.6 + config.absent) and item.missed == 1
    assert memory.report_absent(0, "robot0", "e1", 5)  # a second look: removed
    assert memory.recall("toilet") == []
    assert memory.report_absent(0, "robot0", "e1", 6)  # already forgotten: nothing to do


def test_recall_orders_by_evidence_and_says_when_it_is_confident():
    memory = SiteMemory("house", MridConfig(confident_at=0.8))
    scene = room(8, 4) + [TOILET]
    views = views_message(scene, 1.0, 2.0, viewpoint=0)
    far = (6.5, 0.5, 2.0)
    memory.observe(observation_of(views, detections_message(views, {2: [("toilet", SEEN_AT), ("toilet", far)]}), 0))
    views = views_message(scene, 1.0, 2.0, viewpoint=1)
    memory.observe(observation_of(views, detections_message(views, {2: [("toilet", SEEN_AT)]}), 1))
    objects = memory.recall("toilet")
    assert [o.position[0] for o in objects] == pytest.approx([SEEN_AT[0], far[0]])
    assert memory.is_confident(objects)  # sigmoid(1.8) = 0.86
    assert not memory.is_confident(objects[1:])  # sigmoid(0.9) = 0.71
    assert memory.recall("toilet", min_confidence=0.8) == objects[:1]


def test_a_doubtful_detection_is_remembered_but_not_confident():
    memory = SiteMemory("house")
    views = views_message(room(6, 4) + [TOILET], 1.0, 2.0)
    memory.observe(observation_of(views, detections_message(views, {2: [("toilet", SEEN_AT)]}, score=0.6), 0))
    objects = memory.recall("toilet")
    assert objects[0].evidence == pytest.approx(0.6) and not memory.is_confident(objects)


def test_config_rejects_rules_that_cannot_work():
    with pytest.raises(ValueError):
        MridConfig(miss=0.5)
    with pytest.raises(ValueError):
        MridConfig(remove_below=2.0)  # a new item would be removed at once


def test_qom_memory_where_it_has_evidence_lgr_elsewhere():
    memory = SiteMemory("house")
    observe(memory, room(6, 4) + [TOILET])
    fine = GridFrame(0.0, 0.0, 0.05, 80, 120)  # 6 m x 4 m
    values = np.zeros((80, 120), dtype=np.float32)
    values[:, 60:] = 0.5  # LGR ranked the +x half
    values[:, :60] = 0.125
    layer = pool(fine, values, 0.25)
    assert layer.values.shape == (16, 24) and layer.values.max() == pytest.approx(0.5)
    frame, grid, sources = qom(memory.recall("toilet"), layer, resolution_m=0.25, radius_m=0.5, lgr_weight=0.5)
    item = memory.recall("toilet")[0]
    row, col = frame.to_cell(item.position[0], item.position[2])
    assert grid[row, col] == pytest.approx(item.confidence)
    far_row, far_col = frame.to_cell(5.5, 0.5)
    near_row, near_col = frame.to_cell(0.5, 0.5)
    assert grid[far_row, far_col] == pytest.approx(0.5) and grid[near_row, near_col] == pytest.approx(0.125)
    assert sources["memory"] > 0 and sources["lgr"] > 0
    assert grid.max() <= 1.0 and grid.min() >= 0.0
    assert qom([], None) is None
