"""`lgr perception train`: fit the `learned` detector's network on a dataset of
`lgr perception dataset`, seeded, with checkpoints, resumable.

    lgr perception train --data DIR --out FILE --epochs E --seed S [--resume] [--batch 16] [--lr 3e-3]

Loss: per-pixel cross-entropy at the network's output resolution (80x60: the dataset's class
maps at 160x120 sampled every 2nd pixel), classes weighted by 1 / ln(1.1 + frequency)
(`class_weights`: background is most of the pixels; without it, objects drown). Augmentation: horizontal flips and a per-image gain
and bias on RGB, drawn from the seed. AdamW with a one-cycle schedule. The houses listed in
`--validation` (default: the last two of the manifest) are held out and scored after every
epoch (pixel accuracy, mean IoU over the classes present).

Every `--checkpoint-every` steps and at each epoch's end, `FILE.ckpt` keeps the model,
optimiser, schedule, step and generator states; `--resume` continues from it, and with the
same arguments reaches the same weights as an uninterrupted run (the batch order is a function
of the seed and the epoch). At the end `FILE` holds the weights the detector loads (BatchNorm
still separate, float32) with the class list, architecture and training record.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from lgr_perception.learned.inputs import CLASSES, network_input
from lgr_perception.learned.model import OUTPUT_STRIDE, Architecture, SegmentationNet, parameter_count

log = logging.getLogger(__name__)
WEIGHTS_FORMAT = 1


class Dataset:
    """Every view of one or more dataset directories (their houses `houses`, by id, or all), in
    memory at the network's resolution."""

    def __init__(self, roots: Path | list[Path], houses: list[str] | None = None) -> None:
        roots = [roots] if isinstance(roots, Path) else list(roots)
        rgb, depth, classes, self.houses = [], [], [], []
        for root in roots:
            manifest = json.loads((root / "manifest.json").read_text())
            if list(manifest["classes"]) != list(CLASSES):
                raise ValueError(f"{root}: the dataset's class list differs from this detector's vocabulary")
            for entry in manifest["houses"]:
                if houses is not None and entry["house_id"] not in houses:
                    continue
                with np.load(root / entry["file"]) as shard:
                    rgb.append(shard["rgb"])
                    depth.append(shard["depth"])
                    classes.append(shard["classes"])
                self.houses.append(entry["house_id"])
        self.rgb = np.concatenate(rgb) if rgb else np.zeros((0, 120, 160, 3), np.uint8)
        self.depth = np.concatenate(depth) if depth else np.zeros((0, 120, 160), np.float16)
        self.classes = np.concatenate(classes) if classes else np.zeros((0, 120, 160), np.uint8)

    def __len__(self) -> int:
        return len(self.rgb)


def class_weights(classes: np.ndarray, c: float = 1.1) -> np.ndarray:
    """ENet's weighting, 1 / ln(c + frequency): every object class weighs about the same (9.6 at
    1 % of the pixels, 10.5 at 0.001 %) and background (~80 %) about 1.6, a sixth. (A median-
    frequency weighting gave the many rare small classes the weight and left sofas and chairs
    at background's: after 2.5 epochs 66 % of object pixels were still called background.)"""
    counts = np.bincount(classes.ravel(), minlength=len(CLASSES)).astype(np.float64)
    freq = counts / max(counts.sum(), 1.0)
    return (1.0 / np.log(c + freq)).astype(np.float32)


def batch(data: Dataset, index: np.ndarray, rng: np.random.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs and targets of the views `index`; augmented when `rng` is given."""
    rgb, depth, target = data.rgb[index], data.depth[index].astype(np.float32), data.classes[index]
    if rng is not None:
        flip = rng.random(len(index)) < 0.5
        rgb, depth, target = rgb.copy(), depth.copy(), target.copy()
        rgb[flip], depth[flip], target[flip] = rgb[flip, :, ::-1], depth[flip, :, ::-1], target[flip, :, ::-1]
        gain = rng.uniform(0.75, 1.25, (len(index), 1, 1, 1)).astype(np.float32)
        bias = rng.uniform(-20, 20, (len(index), 1, 1, 3)).astype(np.float32)
        rgb = np.clip(rgb.astype(np.float32) * gain + bias, 0, 255).astype(np.uint8)
    target = target[:, ::OUTPUT_STRIDE, ::OUTPUT_STRIDE]
    return torch.from_numpy(network_input(rgb, depth)), torch.from_numpy(target.astype(np.int64))


def evaluate(model: SegmentationNet, data: Dataset, batch_size: int = 16) -> dict:
    """Pixel accuracy and mean IoU (over classes present in the targets or predictions)."""
    model.eval()
    k = len(CLASSES)
    confusion = np.zeros((k, k), dtype=np.int64)
    with torch.inference_mode():
        for start in range(0, len(data), batch_size):
            x, y = batch(data, np.arange(start, min(start + batch_size, len(data))), None)
            predicted = model(x).argmax(1)
            confusion += np.bincount((y * k + predicted).ravel().numpy(), minlength=k * k).reshape(k, k)
    model.train()
    tp = np.diag(confusion).astype(np.float64)
    union = confusion.sum(0) + confusion.sum(1) - tp
    present = union > 0
    iou = tp[present] / union[present]
    fg = confusion[1:].sum()
    return {"pixel_accuracy": round(float(tp.sum() / max(confusion.sum(), 1)), 4),
            "foreground_recall": round(float(np.diag(confusion)[1:].sum() / max(fg, 1)), 4),
            "mean_iou": round(float(iou.mean()) if len(iou) else 0.0, 4)}


def train(data_dir: Path | list[Path], out: Path, epochs: int, seed: int, batch_size: int = 16, lr: float = 3e-3,
          validation: list[str] | None = None, resume: bool = False, checkpoint_every: int = 100,
          threads: int = 1, arch: Architecture | None = None, max_steps: int | None = None,
          progress: Callable[[int, int, float, float, int], None] | None = None,
          init: Path | None = None) -> dict:
    """Train and write `out`; returns the training record. `data_dir`: one dataset directory or
    several (pooled; `validation` holds a house id out of all of them). `init`: start from the
    network of a weights file of this command (its architecture; `arch` is then ignored) instead
    of a random one. `max_steps` stops early (tests);
    `progress(step, total, smoothed loss, start time, epoch)` is called after every step (the
    command's progress bar). Resuming and each epoch's record are logged."""
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    roots = [data_dir] if isinstance(data_dir, Path) else list(data_dir)
    manifests = [json.loads((root / "manifest.json").read_text()) for root in roots]
    all_houses = list(dict.fromkeys(e["house_id"] for m in manifests for e in m["houses"]))
    held = validation if validation is not None else all_houses[-2:] if len(all_houses) > 2 else []
    unknown = set(held) - set(all_houses)
    if unknown:
        raise ValueError(f"--validation: houses {sorted(unknown)} are not in the dataset")
    train_set = Dataset(roots, [h for h in all_houses if h not in held])
    val_set = Dataset(roots, held) if held else None
    if len(train_set) == 0:
        raise ValueError(f"{', '.join(map(str, roots))}: no training views")
    init_record = None
    if init is not None:
        state = torch.load(init, map_location="cpu", weights_only=True)
        if list(state.get("classes", [])) != list(CLASSES):
            raise ValueError(f"--init {init}: not a weights file of this vocabulary")
        given = Architecture.from_dict(state["architecture"])
        if arch is not None and arch != given and arch != dataclasses.replace(given, context=True):
            raise ValueError(f"--init {init}: its architecture {given} cannot start {arch}")
        arch = arch or given
        init_record = {"file": str(init), "sha256": hashlib.sha256(init.read_bytes()).hexdigest()[:16]}
    arch = arch or Architecture()
    model = SegmentationNet(arch)
    if init is not None:
        missing, unexpected = model.load_state_dict(state["state_dict"], strict=False)
        if unexpected or any(not k.startswith("context.") for k in missing):
            raise ValueError(f"--init {init}: weights do not fit ({missing + unexpected})")
    weights = torch.from_numpy(class_weights(train_set.classes[:, ::OUTPUT_STRIDE, ::OUTPUT_STRIDE]))
    steps_per_epoch = math.ceil(len(train_set) / batch_size)
    total = steps_per_epoch * epochs
    optimiser = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=lr, total_steps=max(total, 1), pct_start=0.15)
    checkpoint = out.with_name(out.name + ".ckpt")
    step, history, seconds = 0, [], 0.0
    config = {"epochs": epochs, "seed": seed, "batch": batch_size, "lr": lr, "validation": held,
              "data": [str(r) for r in roots], "init": init_record, "architecture": arch.to_dict()}
    if resume and checkpoint.is_file():
        state = torch.load(checkpoint, weights_only=False)
        if state["config"] != config:
            raise ValueError(f"{checkpoint} was made with other arguments: {state['config']}")
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        schedule.load_state_dict(state["schedule"])
        step, history, seconds = state["step"], state["history"], state["seconds"]
        torch.set_rng_state(state["torch_rng"])
        log.info("resumed at step %d/%d", step, total)

    def save_checkpoint() -> None:
        tmp = checkpoint.with_name(checkpoint.name + ".tmp")
        torch.save({"config": config, "model": model.state_dict(), "optimiser": optimiser.state_dict(),
                    "schedule": schedule.state_dict(), "step": step, "history": history,
                    "seconds": seconds + time.perf_counter() - started, "torch_rng": torch.get_rng_state()}, tmp)
        tmp.replace(checkpoint)

    out.parent.mkdir(parents=True, exist_ok=True)
    model.train()
    started = time.perf_counter()
    loss_value = float("nan")
    while step < total and (max_steps is None or step < max_steps):
        epoch, within = divmod(step, steps_per_epoch)
        order = np.random.default_rng([seed, epoch]).permutation(len(train_set))
        index = np.sort(order[within * batch_size:(within + 1) * batch_size])
        x, y = batch(train_set, index, np.random.default_rng([seed, epoch, within, 1]))
        loss = F.cross_entropy(model(x), y, weight=weights)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        schedule.step()
        step += 1
        value = float(loss.detach())
        loss_value = 0.9 * loss_value + 0.1 * value if math.isfinite(loss_value) else value
        if progress is not None:
            progress(step, total, loss_value, started - seconds, epoch)
        if step % steps_per_epoch == 0 or step == total:
            record = {"epoch": epoch + 1, "step": step, "loss": round(loss_value, 4),
                      "seconds": round(seconds + time.perf_counter() - started, 1)}
            if val_set is not None and len(val_set):
                record["validation"] = evaluate(model, val_set)
            history.append(record)
            log.info("epoch %s", json.dumps(record))
            save_checkpoint()
        elif step % checkpoint_every == 0:
            save_checkpoint()
    if max_steps is not None and step < total:
        save_checkpoint()
    elapsed = seconds + time.perf_counter() - started
    record = {"data": [str(r) for r in roots], "dataset_views": sum(m["views"] for m in manifests),
              "dataset_houses": all_houses, "init": init_record, "train_views": len(train_set),
              "validation_houses": held, "epochs": epochs, "seed": seed, "batch": batch_size, "lr": lr,
              "steps": step, "training_seconds": round(elapsed, 1), "threads": threads,
              "parameters": parameter_count(model), "torch": torch.__version__, "history": history}
    save_weights(model, out, record)
    return record


def save_weights(model: SegmentationNet, out: Path, record: dict) -> None:
    tmp = out.with_name(out.name + ".tmp")
    torch.save({"format": WEIGHTS_FORMAT, "classes": list(CLASSES), "architecture": model.arch.to_dict(),
                "state_dict": model.state_dict(), "training": json.dumps(record)}, tmp)
    tmp.replace(out)
