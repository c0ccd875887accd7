"""Fine-tune NanoDet (`model.NanoDetG`, from the converted COCO weights) on rendered views.

    python -m lgr_perception.nanodet.training --data DIR [--data DIR ...] --out nanodet-tuned.onnx \
        --minutes 30 --seed 0 [--validation generated_s138 generated_s139]

The data are the datasets of `lgr perception dataset` (per house `<id>.npz`: `rgb`, `instances`,
`classes` at 160x120; `manifest.json` with the class list). Each instance whose type has a COCO
class (`decode.COCO_TYPES`) and at least `min_pixels` pixels becomes a box of that class; the
network sees the 160x120 RGB resized by `INPUT_SCALE` (2.6: 416x312, the scale of the shipped
detector's 320x240 x 1.3, padded to 416x320) and normalised as NanoDet's training was.

The loss is NanoDet's (Generalized Focal Loss): ATSS assignment (per stride the 9 cells nearest a
box's centre, kept when their anchor's IoU with the box reaches the mean + std of the candidates'
and their centre lies inside it; anchor side 5 x stride), quality focal loss (beta 2) on the class
scores of the mapped classes against the IoU of the predicted box, GIoU (weight 2) and
distribution focal loss (weight 0.25) on the positives, weighted by their score. AdamW, linear
warm-up then cosine decay, flips and an RGB gain/bias drawn from the seed, the stem and the first
two CSP stages frozen (generic features; a third less compute per step). Stops after `--epochs`
or `--minutes`, whichever comes first; writes `OUT` (the converted graph with the tuned weights,
`model.write_onnx`), `OUT.pt` (state dict) and `OUT.json` (the record).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from lgr_perception.learned.inputs import CLASSES, SCALE
from lgr_perception.nanodet.decode import BINS, COCO_TYPES, STRIDES, grid_sizes
from lgr_perception.nanodet.detector import CAMERA_DOWNSAMPLE_KEY, CAMERA_SCALE_KEY, network_input, shipped_weights
from lgr_perception.nanodet.model import NanoDetG, load_onnx_weights, write_onnx

log = logging.getLogger(__name__)
INPUT_SCALE = 2.6
"""160x120 dataset views -> 416x312 network pixels (the camera's 320x240 x 1.3)."""
MAPPED = np.array(sorted(COCO_TYPES), dtype=np.int64)
_CLASS_TO_COCO = np.array([{t: k for k, t in COCO_TYPES.items()}.get(c, -1) for c in CLASSES], dtype=np.int64)
TOPK = 9
ANCHOR_SCALE = 5.0


@dataclass
class Sample:
    rgb: np.ndarray
    """(h, w, 3) uint8 at the dataset's resolution."""
    boxes: np.ndarray
    """(K, 4) float x0, y0, x1, y1 (x1, y1 exclusive) at the dataset's resolution."""
    labels: np.ndarray
    """(K,) COCO class index."""
    house: str


def view_boxes(instances: np.ndarray, classes: np.ndarray, min_pixels: int) -> tuple[np.ndarray, np.ndarray]:
    """Boxes and COCO labels of the instances of one view whose type has a COCO class."""
    boxes, labels = [], []
    for instance in np.unique(instances):
        if instance == 0:
            continue
        rows, cols = np.nonzero(instances == instance)
        if len(rows) < min_pixels:
            continue
        coco = _CLASS_TO_COCO[np.bincount(classes[rows, cols]).argmax()]
        if coco < 0:
            continue
        boxes.append([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1])
        labels.append(coco)
    return np.asarray(boxes, dtype=np.float32).reshape(-1, 4), np.asarray(labels, dtype=np.int64)


def load_samples(dirs: list[Path], min_pixels: int = 12) -> list[Sample]:
    """Every view of the datasets, with its boxes (12 px at 160x120 = the detectors' 50 at 320x240)."""
    samples = []
    for folder in dirs:
        manifest = json.loads((folder / "manifest.json").read_text())
        if list(manifest["classes"]) != list(CLASSES):
            raise ValueError(f"{folder}: a dataset of another class list")
        for house in manifest["houses"]:
            data = np.load(folder / f"{house['house_id']}.npz")
            for rgb, ids, cls in zip(data["rgb"], data["instances"], data["classes"]):
                boxes, labels = view_boxes(ids, cls, min_pixels)
                samples.append(Sample(rgb, boxes, labels, house["house_id"]))
    return samples


def anchor_points(image_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor, list[slice]]:
    """Cell centres (N, 2) x, y, their strides (N,) and each stride's slice, row by row."""
    centres, strides, slices, start = [], [], [], 0
    for stride, (rows, cols) in zip(STRIDES, grid_sizes(image_size)):
        y, x = torch.meshgrid(torch.arange(rows), torch.arange(cols), indexing="ij")
        centres.append(torch.stack([(x.flatten() + 0.5) * stride, (y.flatten() + 0.5) * stride], 1).float())
        strides.append(torch.full((rows * cols,), float(stride)))
        slices.append(slice(start, start + rows * cols))
        start += rows * cols
    return torch.cat(centres), torch.cat(strides), slices


def box_iou_matrix(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    area_a = (a[:, 2:] - a[:, :2]).prod(-1)
    area_b = (b[:, 2:] - b[:, :2]).prod(-1)
    return inter / (area_a[:, None] + area_b[None, :] - inter).clamp(min=1e-9)


def atss_assign(centres: torch.Tensor, strides: torch.Tensor, slices: list[slice], gt: torch.Tensor) -> torch.Tensor:
    """Index of the box each cell is assigned to, -1 for background (ATSS, module docstring)."""
    n = len(centres)
    if len(gt) == 0:
        return torch.full((n,), -1, dtype=torch.long)
    half = strides[:, None] * ANCHOR_SCALE / 2
    anchors = torch.cat([centres - half, centres + half], 1)
    ious = box_iou_matrix(anchors, gt)
    gt_centres = (gt[:, :2] + gt[:, 2:]) / 2
    distance = torch.cdist(centres, gt_centres)
    candidates = torch.cat([distance[s].topk(min(TOPK, s.stop - s.start), dim=0, largest=False).indices + s.start
                            for s in slices])
    candidate_ious = ious.gather(0, candidates)
    threshold = candidate_ious.mean(0) + candidate_ious.std(0)
    c = centres[candidates]  # (K, G, 2)
    inside = torch.stack([c[..., 0] - gt[:, 0], c[..., 1] - gt[:, 1], gt[:, 2] - c[..., 0], gt[:, 3] - c[..., 1]],
                         -1).min(-1).values > 0.01
    positive = (candidate_ious >= threshold) & inside
    overlaps = torch.full((n, len(gt)), -1.0)
    g = torch.arange(len(gt)).expand_as(candidates)
    overlaps[candidates[positive], g[positive]] = ious[candidates[positive], g[positive]]
    best, index = overlaps.max(1)
    return torch.where(best >= 0, index, torch.full_like(index, -1))


def giou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    lt = torch.maximum(a[:, :2], b[:, :2])
    rb = torch.minimum(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    union = (a[:, 2:] - a[:, :2]).prod(-1) + (b[:, 2:] - b[:, :2]).prod(-1) - inter
    iou = inter / union.clamp(min=1e-9)
    hull = (torch.maximum(a[:, 2:], b[:, 2:]) - torch.minimum(a[:, :2], b[:, :2])).prod(-1)
    return iou - (hull - union) / hull.clamp(min=1e-9)


def gfl_loss(heads: list[tuple[torch.Tensor, torch.Tensor]], targets: list[tuple[torch.Tensor, torch.Tensor]],
             image_size: tuple[int, int]) -> tuple[torch.Tensor, dict[str, float]]:
    """NanoDet's loss over a batch: heads of `NanoDetG(..., logits=True)`, per image (boxes in input
    pixels, COCO labels)."""
    logits = torch.cat([c for c, _ in heads], 1)[..., torch.from_numpy(MAPPED)]  # (B, N, M)
    reg = torch.cat([r for _, r in heads], 1)  # (B, N, 44)
    centres, strides, slices = anchor_points(image_size)
    column = {int(k): i for i, k in enumerate(MAPPED)}
    quality = torch.zeros_like(logits)
    pos_b, pos_n, pos_boxes = [], [], []
    for b, (boxes, labels) in enumerate(targets):
        assigned = atss_assign(centres, strides, slices, boxes)
        cells = torch.nonzero(assigned >= 0).flatten()
        pos_b.append(torch.full_like(cells, b))
        pos_n.append(cells)
        pos_boxes.append(boxes[assigned[cells]])
        quality[b, cells, torch.tensor([column[int(labels[k])] for k in assigned[cells]], dtype=torch.long)] = 1.0
    pb, pn, target_boxes = torch.cat(pos_b), torch.cat(pos_n), torch.cat(pos_boxes)
    num_pos = max(len(pn), 1)
    stats = {"positives": float(len(pn))}
    if len(pn):
        sides = reg[pb, pn].reshape(-1, 4, BINS)
        expected = (sides.softmax(-1) * torch.arange(BINS, dtype=sides.dtype)).sum(-1) * strides[pn, None]
        c = centres[pn]
        predicted = torch.cat([c - expected[:, :2], c + expected[:, 2:]], 1)
        with torch.no_grad():
            iou = torch.diagonal(box_iou_matrix(predicted, target_boxes)).clamp(min=0)
            is_label = quality[pb, pn] > 0
            quality[pb, pn] = torch.where(is_label, iou[:, None].expand_as(is_label), quality[pb, pn])
            weight = logits[pb, pn].sigmoid().max(-1).values
        box_loss = ((1 - giou(predicted, target_boxes)) * weight).sum() / weight.sum().clamp(min=1e-6)
        distance = torch.cat([c - target_boxes[:, :2], target_boxes[:, 2:] - c], 1) / strides[pn, None]
        distance = distance.clamp(0, BINS - 1 - 0.01).reshape(-1)
        left = distance.floor().long()
        flat = sides.reshape(-1, BINS)
        dfl = (F.cross_entropy(flat, left, reduction="none") * (left + 1 - distance)
               + F.cross_entropy(flat, left + 1, reduction="none") * (distance - left))
        dfl_loss = (dfl * weight.repeat_interleave(4)).sum() / (4 * weight.sum().clamp(min=1e-6))
    else:
        box_loss = dfl_loss = reg.sum() * 0
    score = logits.sigmoid()
    qfl = F.binary_cross_entropy_with_logits(logits, quality, reduction="none") * (score - quality).abs().pow(2)
    qfl_loss = qfl.sum() / num_pos
    total = qfl_loss + 2.0 * box_loss + 0.25 * dfl_loss
    stats.update(qfl=qfl_loss.item(), giou=box_loss.item(), dfl=dfl_loss.item())
    return total, stats


def batch_of(samples: list[Sample], rng: np.random.Generator, augment: bool,
             scale: float = INPUT_SCALE) -> tuple[torch.Tensor, list]:
    images, targets = [], []
    for s in samples:
        rgb, boxes = s.rgb, s.boxes.copy()
        if augment:
            if rng.random() < 0.5:
                rgb = rgb[:, ::-1]
                w = rgb.shape[1]
                boxes[:, [0, 2]] = w - boxes[:, [2, 0]]
            gain = rng.uniform(0.8, 1.2, size=3)
            bias = rng.uniform(-12, 12, size=3)
            rgb = np.clip(rgb.astype(np.float32) * gain + bias, 0, 255).astype(np.uint8)
        images.append(np.ascontiguousarray(rgb))
        targets.append((torch.from_numpy(boxes * scale), torch.from_numpy(s.labels)))
    return torch.from_numpy(network_input(images, scale)), targets


def train(data: list[Path], out: Path, *, epochs: int, minutes: float, seed: int, lr: float = 2e-4,
          batch_size: int = 8, validation: tuple[str, ...] = (), init: Path | None = None,
          threads: int = 1, input_scale: float = INPUT_SCALE) -> dict:
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    samples = load_samples(data)
    train_set = [s for s in samples if s.house not in validation]
    held_out = [s for s in samples if s.house in validation]
    init = init or shipped_weights()
    model = load_onnx_weights(NanoDetG(), init)
    frozen = [model.stem, model.stages[0], model.stages[1]]
    for module in frozen:
        module.requires_grad_(False)
    params = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.AdamW(params, lr=lr, weight_decay=0.05)
    steps_per_epoch = len(train_set) // batch_size
    planned = max(1, epochs * steps_per_epoch)
    warmup = min(50, planned // 10)

    def rate(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * (step - warmup) / max(1, planned - warmup)))

    schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, rate)
    log.info("%d training views (%d boxes), %d held out; %d steps planned, at most %.0f min",
             len(train_set), sum(len(s.labels) for s in train_set), len(held_out), planned, minutes)
    start, step, history = time.monotonic(), 0, []
    size = None
    stopped = "epochs"
    for epoch in range(epochs):
        model.train()
        for mod in frozen:
            mod.eval()
        order = rng.permutation(len(train_set))
        running = []
        for k in range(steps_per_epoch):
            if time.monotonic() - start > minutes * 60:
                stopped = "minutes"
                break
            images, targets = batch_of([train_set[i] for i in order[k * batch_size:(k + 1) * batch_size]], rng, True,
                                       input_scale)
            size = tuple(images.shape[2:])
            loss, stats = gfl_loss(model(images, logits=True), targets, size)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 35.0)
            optimiser.step()
            schedule.step()
            step += 1
            running.append(loss.item())
            if step % 20 == 0:
                log.info("epoch %d step %d/%d loss %.4f (qfl %.3f giou %.3f dfl %.3f, %d positives) %.1f s/step",
                         epoch, step, planned, np.mean(running[-20:]), stats["qfl"], stats["giou"], stats["dfl"],
                         stats["positives"], (time.monotonic() - start) / step)
            if step % 100 == 0:
                torch.save(model.state_dict(), out.with_suffix(out.suffix + ".pt"))
        entry = {"epoch": epoch, "steps": step, "train_loss": float(np.mean(running)) if running else None}
        if held_out:
            entry["validation_loss"] = validation_loss(model, held_out, batch_size, input_scale)
        history.append(entry)
        log.info("epoch %d: %s", epoch, entry)
        if stopped == "minutes":
            break
    model.eval()
    torch.save(model.state_dict(), out.with_suffix(out.suffix + ".pt"))
    record = {"data": [str(d) for d in data], "init": str(init), "seed": seed, "lr": lr, "batch_size": batch_size,
              "epochs": epochs, "minutes": minutes, "stopped_by": stopped, "steps": step,
              "seconds": round(time.monotonic() - start, 1), "training_views": len(train_set),
              "validation": list(validation), "history": history, "input_scale": input_scale,
              "frozen": ["stem", "stages.0", "stages.1"]}
    write_onnx(model, init, out, {"tuned": json.dumps({k: record[k] for k in ("seed", "steps", "lr")}),
                                  CAMERA_DOWNSAMPLE_KEY: str(SCALE), CAMERA_SCALE_KEY: f"{input_scale / SCALE:g}"})
    out.with_suffix(out.suffix + ".json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def validation_loss(model: NanoDetG, samples: list[Sample], batch_size: int, scale: float = INPUT_SCALE) -> float:
    model.eval()
    losses = []
    with torch.no_grad():
        for k in range(0, len(samples), batch_size):
            images, targets = batch_of(samples[k:k + batch_size], np.random.default_rng(0), False, scale)
            loss, _ = gfl_loss(model(images, logits=True), targets, tuple(images.shape[2:]))
            losses.append(float(loss))
    model.train()
    return float(np.mean(losses))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, action="append", required=True)
    parser.add_argument("--out", type=Path, required=True, help="the tuned ONNX file")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lr", type=float, default=2e-4)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--validation", nargs="*", default=[])
    parser.add_argument("--init", type=Path, default=None, help="an ONNX file of NanoDet (default: the shipped one)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--input-scale", type=float, default=INPUT_SCALE,
                        help="network pixels per dataset pixel (default 2.6: 160x120 -> 416x312); "
                             "recorded in the ONNX file, which the detector follows")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    record = train(args.data, args.out, epochs=args.epochs, minutes=args.minutes, seed=args.seed, lr=args.lr,
                   batch_size=args.batch_size, validation=tuple(args.validation), init=args.init, threads=args.threads,
                   input_scale=args.input_scale)
    log.info("%s", json.dumps(record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
