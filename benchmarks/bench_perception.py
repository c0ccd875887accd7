"""Perception: milliseconds per 8-view detection message (decode the depth and instance PNGs,
segment, localise, apply the noise model, build the DetectionsMessage), on views the simulator
renders at sampled positions of both example houses.

Peer: the same work done the usual way with scipy.ndimage's labelled statistics (`find_objects`
for boxes, `sum_labels` for areas, `median` and `mean` per label for the central depth band and
its back-projected centroid), after the same PNG decode. A third line gives the PNG decode
alone, the floor both share. Target: a few ms per message, below the peer.

The `learned` detector (a network on RGB and depth, the shipped weights) is timed in the same
turns: decode of the RGB and depth PNGs, one batched forward pass over the 8 views on the torch
threads it is given (`LGR_PERCEPTION_THREADS`, default 1), instances, localisation. Goal: <= 150 ms per message on 2 cores.
With `LGR_PERCEPTION_WEIGHTS=FILE` (the service's setting) the `learned` line times those weights,
and one more line the shipped ones in the same turns (a candidate against what ships).

The `nanodet` detector (COCO-pretrained NanoDet-g on onnxruntime, RGB only, boxes placed with the
depth) and, when shipped, `nanodet-tuned` and `nanodet-fast` are timed in the same turns: decode of the PNGs, one
batched run of the 8 views at 416x320 on `LGR_PERCEPTION_THREADS` onnxruntime threads, the GFL
decode and NMS, localisation. Same goal.
"""

from __future__ import annotations

import os
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lgr_common import imaging
from lgr_common.messages import EpisodesQuery, HouseRef, ResetCommand, ViewsMessage
from lgr_perception import LearnedConfig, PerceptionConfig, build_detector
from lgr_perception.confusion import DETECTABLE_TYPES
from lgr_perception.detector import available_detectors

from benchmarks.common import emit, log, median_ms

HOUSES = ROOT / "data" / "houses"
POSITIONS_PER_HOUSE = 12
EXAMPLE_HOUSES = ("procthor_4room_mq1", "procthor_kitchen_living_mq8")
DETECTABLE = frozenset(DETECTABLE_TYPES)


def rendered_messages() -> list[ViewsMessage]:
    from lgr_simulator.simulator import Simulator

    sim = Simulator(robot_id="bench")
    messages = []
    try:
        for path in (HOUSES / f"{h}.json" for h in EXAMPLE_HOUSES):
            ref = HouseRef(house_id=path.stem, path=str(path))
            start = sim.episodes(EpisodesQuery(house=ref, count=1, seed=0, min_geodesic_m=0.0)).episodes[0].start
            sim.reset(ResetCommand(episode_id="bench", house=ref, start=start)).raise_for_error()
            for i, pose in enumerate(sim.ground_truth.sample_poses(POSITIONS_PER_HOUSE, seed=1)):
                messages.append(sim.views_at(pose.x, pose.z, episode_id=f"bench-{path.stem}", viewpoint=i))
    finally:
        sim.close()
    return messages


def decode_only(message: ViewsMessage) -> None:
    for view in message.views:
        imaging.decode_depth(view.depth)
        imaging.decode_instances(view.instances)


def scipy_peer(message: ViewsMessage) -> list[list[tuple]]:
    """Area, box, median depth and band centroid of every detectable instance, with ndimage."""
    from scipy import ndimage

    out = []
    for view in message.views:
        depth = imaging.decode_depth(view.depth)
        ids = imaging.decode_instances(view.instances)
        present = [int(i) for i in np.unique(ids) if i and view.instance_labels.get(int(i)) in DETECTABLE]
        if not present:
            out.append([])
            continue
        slices = ndimage.find_objects(ids)
        area = ndimage.sum_labels(np.ones(ids.shape), ids, present)
        finite = np.isfinite(depth)
        labels = np.where(finite, ids, 0)
        median = ndimage.median(np.where(finite, depth, 0.0), labels, present)
        lookup = np.zeros(ids.max() + 1)
        lookup[present] = median
        band = np.where(finite & (np.abs(depth - lookup[ids]) <= np.maximum(0.15, 0.05 * lookup[ids])), labels, 0)
        k = view.intrinsics
        rows, cols = np.mgrid[0:k.height, 0:k.width]
        d = np.where(finite, depth, 0.0)
        cam = [(cols + 0.5 - k.cx) / k.fx * d, (rows + 0.5 - k.cy) / k.fy * d, d]
        centroid = np.stack([ndimage.mean(c, band, present) for c in cam], axis=1)
        transform = np.asarray(view.camera_to_world).reshape(4, 4)
        world = centroid @ transform[:3, :3].T + transform[:3, 3]
        out.append([(i, a, slices[i - 1], tuple(p)) for i, a, p in zip(present, area, world)])
    return out


def interleaved_ms(fns: dict[str, Callable[[ViewsMessage], object]], messages: list[ViewsMessage],
                   repeat: int = 15) -> dict[str, float]:
    """Median milliseconds per message of each function, the functions taking turns."""
    def each(fn: Callable[[ViewsMessage], object]) -> Callable[[], object]:
        return lambda: [fn(m) for m in messages]

    for fn in fns.values():
        median_ms(each(fn), repeat=1, warmup=1)
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            samples[name].append(median_ms(each(fn), repeat=1, warmup=0) / len(messages))
    return {name: statistics.median(values) for name, values in samples.items()}


def main() -> None:
    log("rendering views ...")
    messages = rendered_messages()
    instances = sum(len(v.instance_labels) for m in messages for v in m.views)
    log(f"{len(messages)} messages, {instances / (8 * len(messages)):.1f} labelled instances per view")
    detector = build_detector(PerceptionConfig())

    threads = int(os.environ.get("LGR_PERCEPTION_THREADS", "1"))
    weights = os.environ.get("LGR_PERCEPTION_WEIGHTS", "")
    learned = build_detector(PerceptionConfig(detector="learned", learned=LearnedConfig(threads=threads,
                                                                                         weights=weights)))
    fns = {"ours": detector.detect, "peer": scipy_peer, "floor": decode_only, "learned": learned.detect}
    if weights:
        shipped = build_detector(PerceptionConfig(detector="learned", learned=LearnedConfig(threads=threads)))
        fns["shipped"] = shipped.detect
    nanodets = {name: build_detector(PerceptionConfig(detector=name, learned=LearnedConfig(threads=threads)))
                for name in ("nanodet", "nanodet-tuned", "nanodet-fast") if name in available_detectors()}
    fns.update({name: d.detect for name, d in nanodets.items()})

    # Interleaved, so that the load of the shared machine falls on all of them alike.
    times = interleaved_ms(fns, messages, repeat=5)
    ours, peer, floor = times["ours"], times["peer"], times["floor"]
    detections = sum(len(v.detections) for m in messages for v in detector.detect(m).views)
    emit("perception_detect_8views", ours, "ms", "scipy.ndimage labelled stats", peer,
         detections_per_message=round(detections / len(messages), 1))
    emit("perception_png_decode_8views", floor, "ms", "semantic detector (decode included)", ours)
    found = sum(len(v.detections) for m in messages for v in learned.detect(m).views)
    emit("perception_learned_8views", times["learned"], "ms", "semantic detector (same run)", ours,
         detections_per_message=round(found / len(messages), 1), torch_threads=learned.threads, goal_ms=150,
         weights=learned.weights_id)
    if weights:
        found = sum(len(v.detections) for m in messages for v in shipped.detect(m).views)
        emit("perception_learned_shipped_8views", times["shipped"], "ms", "semantic detector (same run)", ours,
             detections_per_message=round(found / len(messages), 1), weights=shipped.weights_id)
    for name, nanodet in nanodets.items():
        found = sum(len(v.detections) for m in messages for v in nanodet.detect(m).views)
        emit(f"perception_{name.replace('-', '_')}_8views", times[name], "ms", "semantic detector (same run)", ours,
             detections_per_message=round(found / len(messages), 1), onnxruntime_threads=threads, goal_ms=150,
             weights=nanodet.weights_id)


if __name__ == "__main__":
    main()
