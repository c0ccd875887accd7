"""Simulator benchmarks (DESIGN §8), in the larger example house (procthor_4room_mq1):

- views per second of an 8-view capture with EGL (render, decode, encode into a ViewsMessage),
  beside the tiny renderer as peer; of rendering alone; and views per CPU-second (EGL's llvmpipe
  renders on every core, so on a loaded machine wall time understates it); each variant measured
  alone in a process of its own, as an evaluation worker runs one simulator;
- the same with furniture meshes (the default) against every object drawn as its box, per
  renderer, the four taking turns in one run; the share of instances drawn as meshes; the
  first load of the house with an empty mesh cache (conversion) and with a warm one;
- the bumper: milliseconds per metre driven with the exact swept disc, beside pybullet stepping
  a cylinder through the same obstacles (2 cm steps, getClosestPoints) as peer;
- ground truth for a house and one sampled episode (no peer: simulator-internal).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np
import pybullet
from lgr_common.messages import CaptureCommand, EpisodesQuery, HouseRef, MoveCommand, ResetCommand
from lgr_simulator import RenderConfig, Simulator, SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house, read_house_json
from lgr_simulator.world import native_output_logged
from pybullet_utils import bullet_client

from benchmarks.common import emit, log, median_ms

HOUSE = Path(__file__).resolve().parent.parent / "data" / "houses" / "procthor_4room_mq1.json"
REF = HouseRef(house_id="procthor_4room_mq1", path=str(HOUSE))
VIEWPOINTS = 4


VARIANTS = {"egl": RenderConfig(renderer="egl"), "tiny": RenderConfig(renderer="tiny"),
            "egl_boxes": RenderConfig(renderer="egl", meshes=False),
            "tiny_boxes": RenderConfig(renderer="tiny", meshes=False)}
ROUNDS = 3
"""Each variant runs this many times, each time in a fresh process, the variants taking turns."""


def measure_variant(name: str, repeat: int = 3) -> dict[str, list[float]]:
    """Seconds per 8-view capture, per 8 renders alone and CPU seconds per capture (the process,
    all its threads) of one variant, in this process alone: one simulator, as an evaluation
    worker runs it. The first capture of each viewpoint is a warm-up."""
    sim = Simulator(f"bench-{name}", SimulatorConfig(render=VARIANTS[name]))
    try:
        starts = [e.start for e in sim.episodes(EpisodesQuery(house=REF, count=VIEWPOINTS, seed=0)).episodes]
        samples: dict[str, list[float]] = {"capture": [], "render": [], "cpu": []}
        for i, start in enumerate(starts):
            sim.reset(ResetCommand(episode_id="bench", house=REF, start=start)).raise_for_error()
            sim.capture(CaptureCommand(episode_id="bench", viewpoint=i))  # warm-up
            for _ in range(repeat):
                t0, cpu0 = time.perf_counter(), time.process_time()
                sim.capture(CaptureCommand(episode_id="bench", viewpoint=i))
                t1, cpu1 = time.perf_counter(), time.process_time()
                for k in range(8):
                    sim.render(start.x, start.z, 45.0 * k)
                samples["capture"].append(t1 - t0)
                samples["render"].append(time.perf_counter() - t1)
                samples["cpu"].append(cpu1 - cpu0)
        samples["renderer"] = sim.renderer  # type: ignore[assignment]
        return samples
    finally:
        sim.close()


def capture_rates(rounds: int = ROUNDS) -> dict[str, tuple[float, ...]]:
    """{variant: (capture views/s, render-only views/s, capture views per CPU-second)} for EGL
    and tiny, with meshes and with boxes. Each measurement is one variant alone in a process of
    its own (an EGL context per process, as in an evaluation worker: switching between several
    simulators in one process slows the capture after each switch, which no evaluation does),
    the variants taking turns, `rounds` times, so all see the same load on a shared machine."""
    samples: dict[str, dict[str, list[float]]] = {n: {"capture": [], "render": [], "cpu": []} for n in VARIANTS}
    for _ in range(rounds):
        for name in VARIANTS:
            out = subprocess.run([sys.executable, __file__, "--variant", name], capture_output=True, text=True,
                                 check=True, cwd=Path(__file__).resolve().parent.parent)
            measured = json.loads(out.stdout.strip().splitlines()[-1])
            renderer = measured.pop("renderer")
            if name.startswith("egl") and renderer != "egl":
                log("the EGL plugin did not load: the egl columns are the tiny renderer")
            for key, values in measured.items():
                samples[name][key].extend(values)
    return {name: tuple(8 / float(np.median(samples[name][k])) for k in ("capture", "render", "cpu"))
            for name in VARIANTS}


def breakdown(repeat: int = 24) -> dict[str, tuple[float, float]]:
    """Where an EGL capture with meshes goes, per view: {stage: (median wall ms, median CPU ms of
    the process)} for pybullet's getCameraImage with and without its segmentation pass, our
    frame (depth, instance lookup, gain) around it, and the three PNG encodings."""
    from lgr_common import imaging

    sim = Simulator("bench-breakdown", SimulatorConfig(render=VARIANTS["egl"]))
    try:
        start = sim.episodes(EpisodesQuery(house=REF, count=1, seed=0)).episodes[0].start
        sim.reset(ResetCommand(episode_id="bench", house=REF, start=start)).raise_for_error()
        world = sim._world_for(sim._loaded)
        client, render = world.client, world.render_config
        views = [world.camera(start.x, start.z, 45.0 * k)[1] for k in range(8)]
        kind = pybullet.ER_BULLET_HARDWARE_OPENGL if world.renderer == "egl" else pybullet.ER_TINY_RENDERER

        def camera(k: int, flags: int) -> None:  # the call World.render makes, for the same 8 views
            client.getCameraImage(render.width, render.height, views[k], world._projection, renderer=kind,
                                  flags=flags, shadow=0, lightDirection=world.lighting.direction)

        frames = [world.render(start.x, start.z, 45.0 * k) for k in range(8)]
        stages = {
            "camera_with_segmentation": lambda k: camera(k, pybullet.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX),
            "camera_without_segmentation": lambda k: camera(k, pybullet.ER_NO_SEGMENTATION_MASK),
            "frame": lambda k: world.render(start.x, start.z, 45.0 * k),
            "encode_rgb": lambda k: imaging.encode_rgb(frames[k].rgb),
            "encode_depth": lambda k: imaging.encode_depth(frames[k].depth_m),
            "encode_instances": lambda k: imaging.encode_instances(frames[k].instances),
        }
        result = {}
        for name, stage in stages.items():
            wall, cpu = [], []
            for i in range(repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                stage(i % 8)
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            result[name] = (float(np.median(wall)) * 1000, float(np.median(cpu)) * 1000)
        return result
    finally:
        sim.close()


def first_load_s() -> tuple[float, float]:
    """Seconds to build the house's world with an empty mesh cache (import of the converter and
    conversion of every model it needs included) and again with that cache warm."""
    with tempfile.TemporaryDirectory() as cache:
        times = []
        for _ in range(2):
            sim = Simulator("bench-load", SimulatorConfig(render=RenderConfig(mesh_cache_dir=cache)))
            try:
                t0 = time.perf_counter()
                sim.load_house(REF)
                times.append(time.perf_counter() - t0)
            finally:
                sim.close()
    return times[0], times[1]


def bumper_ms_per_m(sim: Simulator, segments: list[tuple[tuple[float, float], tuple[float, float]]]) -> tuple[float, list[float]]:
    """Our swept disc: (ms per metre driven, stop distance per segment), each from a reset."""
    stops, seconds = [], 0.0
    for (x0, z0), end in segments:
        sim.reset(ResetCommand(episode_id="bench", house=REF, start={"x": x0, "z": z0})).raise_for_error()
        start_time = time.perf_counter()
        result, _ = sim.move(MoveCommand(episode_id="bench", waypoints=[end]))
        seconds += time.perf_counter() - start_time
        stops.append(result.distance_m)
    return seconds * 1000 / sum(stops), stops


def pybullet_sweep_ms_per_m(truth: GroundTruth, segments, step_m: float = 0.02) -> tuple[float, list[float]]:
    """The peer: a pybullet cylinder stepped along each segment, stopping at the first step whose
    closest-point query finds contact. Returns (ms per metre driven, stop distance per segment)."""
    with native_output_logged():
        client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        for obstacle in truth.plan.obstacles:
            p = obstacle.polygon
            centre = p.mean(axis=0)
            ex, ez = np.linalg.norm(p[1] - p[0]) / 2, np.linalg.norm(p[2] - p[1]) / 2
            yaw = math.atan2(*(p[1] - p[0])[::-1])
            shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[ex, ez, 0.5])
            client.createMultiBody(0, shape, -1, [centre[0], centre[1], 0.5], client.getQuaternionFromEuler([0, 0, yaw]))
        # A dynamic body (mass 1): pybullet computes no contacts between two fixed ones.
        robot = client.createMultiBody(1, client.createCollisionShape(pybullet.GEOM_CYLINDER, radius=truth.config.robot_radius_m,
                                                                      height=0.9), -1, [0, 0, 0.5])
        stops, driven = [], 0.0
        start_time = time.perf_counter()
        for (x0, z0), (x1, z1) in segments:
            length = math.hypot(x1 - x0, z1 - z0)
            ux, uz = (x1 - x0) / length, (z1 - z0) / length
            travelled = 0.0
            while travelled < length:
                step = min(step_m, length - travelled)
                client.resetBasePositionAndOrientation(robot, [x0 + ux * (travelled + step), z0 + uz * (travelled + step), 0.5],
                                                       [0, 0, 0, 1])
                client.performCollisionDetection()
                if client.getContactPoints(bodyA=robot):
                    break
                travelled += step
            stops.append(travelled)
            driven += travelled
        return (time.perf_counter() - start_time) * 1000 / driven, stops
    finally:
        with native_output_logged():
            client.disconnect()


def main() -> None:
    log(f"rendering {VIEWPOINTS} viewpoints x 8 views in {HOUSE.name}")
    rates = capture_rates()
    emit("sim_capture_views_per_s", rates["egl"][0], "views/s", "pybullet tiny renderer (same capture)", rates["tiny"][0],
         house=HOUSE.name, size="320x240", note="capture = render + decode + PNG-encode into a ViewsMessage")
    emit("sim_render_views_per_s", rates["egl"][1], "views/s", "pybullet tiny renderer (render only)", rates["tiny"][1],
         house=HOUSE.name)
    # CPU time is what the machine pays whatever the other processes do: the fair cost under load.
    emit("sim_capture_views_per_cpu_s", rates["egl"][2], "views/cpu-s", "pybullet tiny renderer (same capture)",
         rates["tiny"][2], house=HOUSE.name)
    for renderer in ("egl", "tiny"):
        emit(f"sim_capture_views_per_s_meshes_{renderer}", rates[renderer][0], "views/s",
             f"every object a box ({renderer}, same run)", rates[f"{renderer}_boxes"][0], house=HOUSE.name,
             render_only_views_per_s=round(rates[renderer][1], 2),
             boxes_render_only_views_per_s=round(rates[f"{renderer}_boxes"][1], 2),
             views_per_cpu_s=round(rates[renderer][2], 2),
             boxes_views_per_cpu_s=round(rates[f"{renderer}_boxes"][2], 2))
    out = subprocess.run([sys.executable, __file__, "--breakdown"], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parent.parent)
    stages = json.loads(out.stdout.strip().splitlines()[-1])
    emit("sim_capture_breakdown_ms_per_view", sum(w for w, _ in stages.values()) - stages["camera_with_segmentation"][0]
         - stages["camera_without_segmentation"][0], "ms/view", house=HOUSE.name,
         note="'frame' includes getCameraImage with segmentation; each stage [wall ms, CPU ms]",
         **{name: [round(w, 2), round(c, 2)] for name, (w, c) in stages.items()})
    from lgr_common.vocabulary import TARGET_TYPES
    from lgr_simulator import meshes

    counts = {"instances": 0, "meshes": 0, "targets": 0, "target_meshes": 0}
    houses = sorted(HOUSE.parent.glob("*.json"))
    for file in houses:
        house = parse_house(read_house_json(file), file.stem)
        for key, value in meshes.coverage(house.objects, meshes.library(), house.digest, TARGET_TYPES).items():
            counts[key] += value
    emit("sim_mesh_coverage", counts["meshes"] / counts["instances"], "share of instances", houses=len(houses),
         instances=counts["instances"], target_share=round(counts["target_meshes"] / counts["targets"], 4),
         targets=counts["targets"])
    cold, warm = first_load_s()
    emit("sim_house_first_load_s", cold, "s", "the same with the mesh cache warm", warm, house=HOUSE.name)

    truth_ms = median_ms(lambda: GroundTruth(parse_house(read_house_json(HOUSE), "bench"), SimulatorConfig()), repeat=5, warmup=1)
    emit("sim_ground_truth_ms", truth_ms, "ms", house=HOUSE.name)

    sim = Simulator("bench", SimulatorConfig(render=RenderConfig(renderer="tiny")))
    try:
        episodes_ms = median_ms(lambda: sim.episodes(EpisodesQuery(house=REF, count=20, seed=1)), repeat=3, warmup=1) / 20
        emit("sim_episode_sample_ms", episodes_ms, "ms/episode", house=HOUSE.name)
        sim.reset(ResetCommand(episode_id="bench", house=REF,
                               start=sim.episodes(EpisodesQuery(house=REF, count=1, seed=0)).episodes[0].start))
        truth = sim.ground_truth
        rng = np.random.default_rng(0)
        starts = truth.sample_poses(40, seed=2)
        segments = [((p.x, p.z), (p.x + 12 * math.sin(a), p.z + 12 * math.cos(a)))
                    for p, a in zip(starts, rng.uniform(0, 2 * math.pi, len(starts)))]
        ours, stops = bumper_ms_per_m(sim, segments)
        peer, peer_stops = pybullet_sweep_ms_per_m(truth, segments)
    finally:
        sim.close()
    emit("sim_bumper_ms_per_m", ours, "ms/m", "pybullet cylinder stepped 2 cm (getContactPoints)", peer,
         metres=round(sum(stops), 1), segments=len(segments),
         peer_median_stop_difference_m=round(float(np.median(np.abs(np.array(peer_stops) - np.array(stops)))), 4))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--variant"]:  # one variant, in this process alone (capture_rates)
        print(json.dumps(measure_variant(sys.argv[2])))
    elif sys.argv[1:2] == ["--breakdown"]:
        print(json.dumps(breakdown()))
    else:
        main()
