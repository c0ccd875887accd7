"""`lgr perception dataset`: rendered views with their instance masks and labels, for training
the `learned` detector, from the *tuning* houses and procedurally generated houses only.

    lgr perception dataset --set tuning --generated 100-139 --views-per-house 80 --seed 0 --out DIR
    lgr perception dataset --house data/houses/procthor_4room_mq1.json --views-per-house 8 --out DIR

A house of the `report` set (`lgr_eval.episodes.sets`), a real one by its id or a generated one
by its seed, is refused: the detector is measured on those. Per house, `--views-per-house` robot
positions are drawn with the seed (`GroundTruth.sample_poses`, reachable cells, uniform yaw) and
one view is rendered there at the drawn heading. `--target-views M` adds M views per house
aimed at the six ObjectNav targets (`target_poses`): a target instance of the house drawn
uniformly, a reachable cell 0.8-3 m from its centre, the heading towards it give or take 15
degrees; a draw whose view shows fewer than `TARGET_MIN_PIXELS` of that instance is drawn again
(at most `TARGET_DRAWS` times, then kept). Random views hold few targets at close range (the
detector's goal), so these raise their share. Each house's views go to `DIR/<house id>.npz`
at the network's resolution (`lgr_perception.learned.inputs`): `rgb` (N, h, w, 3) uint8, `depth`
(N, h, w) float16 metres (NaN = no return), `instances` (N, h, w) uint16 and `classes` (N, h, w)
uint8 (0 = background, else 1 + index in DETECTABLE_TYPES). `DIR/manifest.json` records the
houses (id, source, digest, views), the seed, the render settings, the class vocabulary and per
class the pixels and instances. The same arguments give the same files.
"""

from __future__ import annotations

import json
import logging
import sys
import time
import zlib
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np
from lgr_common.geometry import heading_of
from lgr_common.messages import HouseRef, RobotPose
from lgr_common.vocabulary import TARGET_TYPES
from lgr_perception.learned.inputs import CLASSES, SCALE, class_map, downsample_nearest, downsample_rgb
from lgr_simulator.simulator import Simulator

from lgr_eval.episodes.sets import SETS, generated_id

log = logging.getLogger(__name__)
FORMAT_VERSION = 1
TARGET_RANGE_M = (0.8, 3.0)
TARGET_JITTER_DEG = 15.0
TARGET_MIN_PIXELS = 100
"""Pixels of the aimed-at instance (at the camera's 320x240) a target view should show."""
TARGET_DRAWS = 4


def held_out_ids() -> set[str]:
    """House ids of the report set: never in a training set."""
    report = SETS["report"]
    return {*report.real, *(generated_id(s) for s in report.generated)}


def parse_seeds(text: str) -> list[int]:
    """"100-139,150" -> [100, ..., 139, 150]."""
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        lo, _, hi = part.partition("-")
        seeds.extend(range(int(lo), int(hi or lo) + 1))
    return seeds


def target_poses(objects: list, reachable_xz: np.ndarray, count: int, rng: np.random.Generator
                 ) -> list[tuple[RobotPose, int]]:
    """`count` (pose, instance id) pairs aimed at target instances (module docstring); [] when the
    house has no target with a reachable cell in range. `reachable_xz` (N, 2) world cell centres."""
    targets = [o for o in objects if o.object_type in TARGET_TYPES]
    candidates = []
    for obj in targets:
        d = np.hypot(reachable_xz[:, 0] - obj.position[0], reachable_xz[:, 1] - obj.position[2])
        cells = np.flatnonzero((d >= TARGET_RANGE_M[0]) & (d <= TARGET_RANGE_M[1]))
        if len(cells):
            candidates.append((obj, cells))
    if not candidates:
        return []
    poses = []
    for _ in range(count):
        obj, cells = candidates[int(rng.integers(len(candidates)))]
        x, z = reachable_xz[cells[int(rng.integers(len(cells)))]]
        yaw = heading_of(obj.position[0] - x, obj.position[2] - z) + rng.uniform(-TARGET_JITTER_DEG, TARGET_JITTER_DEG)
        poses.append((RobotPose(x=float(x), z=float(z), yaw_deg=round(float(yaw) % 360.0, 3)), obj.instance_id))
    return poses


def build(houses: list[Path], views_per_house: int, seed: int, out: Path,
          sources: dict[str, str] | None = None, target_views: int = 0) -> dict:
    """Render the dataset into `out`; returns the manifest. Raises ValueError for a held-out house."""
    held_out = held_out_ids()
    for path in houses:
        if path.stem in held_out:
            raise ValueError(f"house {path.stem} belongs to the report set: it is never trained on")
    out.mkdir(parents=True, exist_ok=True)
    sim = Simulator(robot_id="perception-dataset")
    entries, pixels, instances_per_class = [], Counter(), Counter()
    started = time.perf_counter()
    try:
        for n, path in enumerate(houses):
            ref = HouseRef(house_id=path.stem, path=str(path.resolve()))
            house = sim.load_house(ref)
            labels = {obj.instance_id: obj.object_type for obj in house.objects}
            frames = [sim.render(p.x, p.z, p.yaw_deg) for p in sim.ground_truth.sample_poses(views_per_house, seed)]
            frames += _target_frames(sim, house, target_views, seed)
            rgb, depth, ids, classes = [], [], [], []
            for frame in frames:
                small_ids = downsample_nearest(frame.instances)
                small_classes = class_map(small_ids, labels)
                rgb.append(downsample_rgb(frame.rgb))
                depth.append(downsample_nearest(frame.depth_m).astype(np.float16))
                ids.append(small_ids)
                classes.append(small_classes)
                counts = np.bincount(small_classes.ravel(), minlength=len(CLASSES))
                pixels.update({CLASSES[c]: int(k) for c, k in enumerate(counts) if k and c})
                present = np.unique(small_ids[small_classes > 0])
                instances_per_class.update(labels[int(i)] for i in present)
            shard = out / f"{path.stem}.npz"
            tmp = shard.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, rgb=np.stack(rgb), depth=np.stack(depth), instances=np.stack(ids),
                                classes=np.stack(classes))
            tmp.replace(shard)
            entries.append({"house_id": path.stem, "source": (sources or {}).get(path.stem, str(path)),
                            "digest": house.digest, "views": len(frames), "file": shard.name})
            elapsed = time.perf_counter() - started
            total = sum(e["views"] for e in entries)
            print(f"\r[{n + 1}/{len(houses)}] {path.stem}: {total} views, {total / elapsed:.1f} views/s",
                  end="", file=sys.stderr, flush=True)
        renderer = sim.renderer
    finally:
        sim.close()
    print(file=sys.stderr)
    manifest = {
        "format_version": FORMAT_VERSION, "seed": seed, "views_per_house": views_per_house,
        "target_views_per_house": target_views,
        "views": sum(e["views"] for e in entries), "houses": entries,
        "render": {**asdict(sim.config.render), "renderer": renderer, "scale": SCALE},
        "classes": list(CLASSES),
        "pixels_per_class": dict(sorted(pixels.items())),
        "instances_per_class": dict(sorted(instances_per_class.items())),
        "seconds": round(time.perf_counter() - started, 1),
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _target_frames(sim: Simulator, house, count: int, seed: int) -> list:
    """The frames of `count` target views of the loaded house (module docstring)."""
    if count <= 0:
        return []
    gt = sim.ground_truth
    rows, cols = np.nonzero(gt.reachable())
    reachable_xz = np.stack(gt.frame.to_world(rows, cols), axis=1)
    rng = np.random.default_rng([seed, zlib.crc32(house.digest.encode()), 1])
    frames = []
    for _ in range(count):
        frame = None
        for _ in range(TARGET_DRAWS):
            drawn = target_poses(house.objects, reachable_xz, 1, rng)
            if not drawn:
                return frames
            pose, instance = drawn[0]
            frame = sim.render(pose.x, pose.z, pose.yaw_deg)
            if int((frame.instances == instance).sum()) >= TARGET_MIN_PIXELS:
                break
        frames.append(frame)
    return frames
