"""Furniture meshes and the house's appearance: deterministic, varied, exact instance ids."""

from __future__ import annotations

import json

import numpy as np
import pybullet
import pytest
from lgr_common import imaging
from lgr_common.geometry import backproject
from lgr_common.messages import HouseRef
from lgr_common.vocabulary import TARGET_TYPES
from lgr_simulator import RenderConfig, Simulator, SimulatorConfig, appearance, meshes
from lgr_simulator.cli import house_main
from lgr_simulator.house import parse_house, read_house_json
from lgr_simulator.priors import assets
from lgr_simulator.world import World

from tests.conftest import HOUSES
from tests.simulator.conftest import BIG_HOUSE
from tests.simulator.houses import obj, single_room


def _world(house_file=BIG_HOUSE, **render) -> World:
    house = parse_house(read_house_json(house_file), house_file.stem, str(house_file))
    return World(house, SimulatorConfig(render=RenderConfig(**render)))


def _instance_colors(world: World) -> dict[int, list[tuple[float, ...]]]:
    """The colours pybullet holds for each instance's parts (what it draws)."""
    colors: dict[int, list[tuple[float, ...]]] = {}
    for body in range(world.client.getNumBodies()):
        for row in world.client.getVisualShapeData(body):
            instance = int(world._lookup[body, row[1] + 1])
            if instance:
                colors.setdefault(instance, []).append(tuple(round(c, 4) for c in row[7][:3]))
    return colors


def test_the_same_house_renders_identical_pixels_in_fresh_worlds():
    frames = []
    for _ in range(2):
        world = _world()
        try:
            frames.append(world.render(7.75, 9.75, 315.0))
        finally:
            world.close()
    a, b = frames
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.instances, b.instances)
    assert np.array_equal(np.nan_to_num(a.depth_m), np.nan_to_num(b.depth_m))
    assert len(np.unique(a.instances)) > 5  # a furnished view, not an empty wall


def test_two_instances_of_one_type_can_differ_in_colour_and_a_house_is_not_a_colour_table():
    world = _world()
    try:
        colors = _instance_colors(world)
        house = world.house
    finally:
        world.close()
    chairs = [o.instance_id for o in house.objects if o.object_type == "Chair"]
    assert len(chairs) >= 4
    assert len({tuple(colors[i]) for i in chairs}) >= 2
    # A wooden chair and a wooden table may share a colour class, but no type owns one colour:
    # at least one colour of the chairs shows up on an object of another type.
    others = {c for o in house.objects if o.object_type != "Chair" for c in colors.get(o.instance_id, [])}
    chair_colors = {c for i in chairs for c in colors[i]}
    assert len(chair_colors) > 2 and chair_colors != others


def test_another_house_digest_changes_colours_light_and_models_but_not_the_geometry_it_is_scaled_to():
    base = read_house_json(BIG_HOUSE)
    other = json.loads(json.dumps(base))
    other["metadata"] = {**other.get("metadata", {}), "note": "a different digest"}
    a, b = (parse_house(d, "h", "h") for d in (base, other))
    assert a.digest != b.digest
    assert appearance.lighting(a.digest) != appearance.lighting(b.digest)
    classes = ["wood", "fabric", "metal"]
    differing = sum(appearance.part_colors(a.digest, o.instance_id, classes)
                    != appearance.part_colors(b.digest, o.instance_id, classes) for o in a.objects)
    assert differing > len(a.objects) * 0.8


def test_every_visible_pixel_of_an_object_carries_its_id_and_lies_in_its_box():
    sim = Simulator("robot0", SimulatorConfig())
    try:
        sim.load_house(HouseRef(house_id="mq1", path=str(BIG_HOUSE)))
        boxes = {o.instance_id: o for o in sim.house.objects}
        message = sim.views_at(7.75, 9.75)
    finally:
        sim.close()
    checked = 0
    for view in message.views:
        ids = imaging.decode_instances(view.instances)
        depth = imaging.decode_depth(view.depth)
        assert set(np.unique(ids)) - {0} == set(view.instance_labels)
        for instance in set(view.instance_labels):
            rows, cols = np.nonzero((ids == instance) & np.isfinite(depth))
            if len(rows) < 20:
                continue
            points = backproject(depth, view.intrinsics, view.camera_to_world, (rows, cols))
            o = boxes[instance]
            assert view.instance_labels[instance] == o.object_type
            # into the object's own frame (Unity yaw turns +z towards +x)
            t = np.radians(o.yaw_deg)
            d = points - np.array(o.position)
            local = np.column_stack([d[:, 0] * np.cos(t) - d[:, 2] * np.sin(t), d[:, 1],
                                     d[:, 0] * np.sin(t) + d[:, 2] * np.cos(t)])
            inside = (np.abs(local) <= np.array(o.size) / 2 + 0.02).all(axis=1)
            assert inside.mean() > 0.99, (o.object_type, inside.mean())
            checked += 1
    assert checked >= 10


@pytest.mark.parametrize("object_type", TARGET_TYPES)
def test_every_target_type_renders_as_a_mesh_for_every_asset_of_it(object_type):
    library = meshes.library()
    sizes = [a.size for a in assets().values() if a.object_type == object_type]
    assert sizes
    for n, size in enumerate(sizes):
        placement = library.placement(object_type, size, n)
        assert placement is not None and placement.mesh.parts
        ex, ey, ez = placement.mesh.extent
        sx, sy, sz = placement.scale  # the part files' axes: Unity x, z, y
        fitted = (sy * ez, sz * ey, sx * ex) if placement.turned else (sx * ex, sz * ey, sy * ez)
        assert np.allclose(fitted, size, rtol=1e-6)


def _bounds(files: list[str]) -> np.ndarray:
    vertices = np.array([[float(v) for v in line.split()[1:]] for f in files
                         for line in open(f, encoding="utf-8") if line.startswith("v ")])
    return vertices.max(axis=0) - vertices.min(axis=0)


@pytest.mark.parametrize("size", [(1.6, 0.75, 0.9), (0.9, 0.75, 1.6)])
def test_the_fitted_files_have_exactly_the_asset_box_turned_or_not(tmp_path, size):
    library = meshes.MeshLibrary(tmp_path)
    placement = library.placement("DiningTable", size, 0)
    assert placement is not None
    # a table long along z turns the (long along x) kit tables rather than stretching them
    assert placement.turned == (size[2] > size[0])
    extent = _bounds(library.fitted_files(placement))  # bullet axes: Unity x, z, y
    assert np.allclose(extent, (size[0], size[2], size[1]), atol=2e-5)


def test_settings_reach_the_render_config():
    from lgr_simulator.settings import SimulatorSettings

    render = SimulatorSettings(sim_meshes=False, sim_rgb_noise=2.0, sim_depth_noise=0.002,
                               sim_mesh_cache="/tmp/x").config().render
    assert (render.meshes, render.rgb_noise_std, render.depth_noise) == (False, 2.0, 0.002)
    assert render.mesh_cache_dir == "/tmp/x"
    assert SimulatorSettings().config().render.meshes is True


def test_coverage_of_the_example_houses_meets_the_goals(capsys):
    assert house_main(["coverage", *map(str, sorted(HOUSES.glob("*.json")))]) == 0
    total = capsys.readouterr().out.strip().splitlines()[-1]
    counts = [tuple(map(int, part.split()[0].split("/"))) for part in total.split(": ", 1)[1].split(", ")[:2]]
    (meshes_drawn, instances), (targets_drawn, targets) = counts
    assert targets_drawn == targets > 0
    assert meshes_drawn >= 0.8 * instances


def test_a_world_with_meshes_off_draws_boxes_and_the_same_instance_ids_where_boxes_are_full():
    house = single_room(objects=[obj("0|0", "Fridge_5", 4.5, 0.8463, 1.2, 0)])
    frames = {}
    for use in (True, False):
        sim = Simulator("robot0", SimulatorConfig(render=RenderConfig(meshes=use)))
        try:
            sim.load_house(HouseRef(house_id="fridge", house=house))
            frames[use] = sim.render(1.0, 1.2, 90.0)
        finally:
            sim.close()
    with_mesh, boxes = frames[True].instances == 1, frames[False].instances == 1
    assert with_mesh.sum() > 0.5 * boxes.sum()
    assert not (with_mesh & ~boxes).any()  # a mesh never leaves its box
    assert not np.array_equal(frames[True].rgb, frames[False].rgb)


def test_meshes_are_converted_once_into_a_cache_keyed_by_the_file_hash(tmp_path):
    first = meshes.MeshLibrary(tmp_path)
    bed = first.mesh("kit/bedDouble")
    assert bed is not None and len(bed.parts) >= 3
    folders = list(tmp_path.iterdir())
    assert len(folders) == 1 and "kit-bedDouble-" in folders[0].name
    stamp = {p: p.stat().st_mtime_ns for p in folders[0].iterdir()}
    again = meshes.MeshLibrary(tmp_path).mesh("kit/bedDouble")
    assert again == bed and {p: p.stat().st_mtime_ns for p in folders[0].iterdir()} == stamp
    # each part loads in pybullet with its own colour
    client = pybullet.connect(pybullet.DIRECT)
    try:
        shape = pybullet.createVisualShapeArray(
            shapeTypes=[pybullet.GEOM_MESH] * len(bed.parts), fileNames=[p.path for p in bed.parts],
            rgbaColors=[[*p.color, 1] for p in bed.parts], physicsClientId=client)
        assert shape >= 0
    finally:
        pybullet.disconnect(client)


def test_a_missing_model_falls_back_to_a_box(tmp_path, monkeypatch):
    library = meshes.MeshLibrary(tmp_path)
    monkeypatch.setitem(meshes.MODELS, "Toilet", ("kit/noSuchToilet",))
    assert library.placement("Toilet", (0.5, 0.8, 0.7), 0) is None
    assert library.placement("Bed", (1.6, 0.9, 2.1), 0) is not None
    assert library.failures == 1


def test_walls_and_floors_follow_the_house_materials():
    given = (0.1, 0.2, 0.3)
    assert appearance.wall_color("d", "wall|1", given) == given
    assert appearance.wall_color("d", "wall|1", None) == appearance.wall_color("d", "wall|1", None)
    assert appearance.floor_kind("LightWoodCabinetsDUll") == "wood"
    assert appearance.floor_kind("WhiteMarble") == "tile"
    wood = appearance.floor_color("d", "room|1", "DarkWoodFloors")
    assert min(np.abs(np.array(wood) - np.array(p)).max() for p in appearance.FLOOR_PALETTES["wood"]) < 0.2


def test_sensor_noise_is_off_by_default_seeded_and_grows_with_distance():
    # One EGL world per thread at a time (the plugin's context belongs to the last one loaded).
    plain = _world()
    try:
        a = plain.render(7.75, 9.75, 315.0)
    finally:
        plain.close()
    noisy = _world(rgb_noise_std=4.0, depth_noise=0.0016)
    try:
        b, again = noisy.render(7.75, 9.75, 315.0), noisy.render(7.75, 9.75, 315.0)
    finally:
        noisy.close()
    assert np.array_equal(b.rgb, again.rgb)
    assert 2.0 < np.abs(a.rgb.astype(float) - b.rgb).mean() < 6.0
    both = np.isfinite(a.depth_m) & np.isfinite(b.depth_m)
    true, error = a.depth_m[both], np.abs(a.depth_m - b.depth_m)[both]
    near, far = true < np.quantile(true, 0.2), true > np.quantile(true, 0.8)
    expected = (np.median(true[far]) / np.median(true[near])) ** 2  # sigma grows with z**2
    assert expected > 2
    assert np.median(error[far]) / np.median(error[near]) > 0.6 * expected
