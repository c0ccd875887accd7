"""A PNG of an episode's final map, for a person: cropped to the house (every cell the robot
saw, its path and the target), with a legend, a scale bar and a title; occupancy grid, fused
score map, frontiers, the path coloured by time from its start (S) to its end (E), the
viewpoints (numbered, where the backend knows them) and the target (ground-truth footprints in
red, detected instances as magenta crosses).

Drawn with Pillow (no plotting stack), one grid cell a few pixels wide."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from lgr_common.geometry import GridFrame
from lgr_common.messages import CellState, HouseRef, MapState, NavigateResult

if TYPE_CHECKING:
    from lgr_eval.episodes.tasks import EpisodeTask

log = logging.getLogger(__name__)

UNKNOWN, FREE, OCCUPIED = (190, 190, 190), (255, 255, 255), (40, 40, 40)
SCORE = np.array([255, 140, 0], dtype=np.float64)
FRONTIER, PATH, TARGET, DETECTED = (30, 90, 255), (0, 160, 60), (220, 0, 0), (200, 0, 200)
MAX_SIDE_PX = 800


@lru_cache(maxsize=16)
def _footprints(house: str, path: str | None, target_type: str) -> list[np.ndarray]:
    import json

    try:
        from lgr_simulator.house import house_json, parse_house
    except ImportError:  # the evaluator image (--mode services) has no simulator package
        log.warning("no ground-truth footprints in the pictures: the simulator package is not installed")
        return []
    ref = HouseRef(house_id="picture", path=path) if path else HouseRef(house_id="picture", house=json.loads(house))
    data, file = house_json(ref)
    return [o.footprint() for o in parse_house(data, "picture", file).objects if o.object_type == target_type]


def target_footprints(house: HouseRef, target_type: str) -> list[np.ndarray]:
    import json

    inline = json.dumps(house.house, sort_keys=True) if house.house is not None else ""
    return _footprints(inline, house.path, target_type)


LEGEND_W, TITLE_H, MARGIN_M = 230, 40, 0.6
START, VIEWPOINT = (0, 170, 0), (255, 255, 255)


def _font(size: int) -> ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def time_colour(t: float) -> tuple[int, int, int]:
    """The path's colour at fraction `t` of the episode: dark blue (start) to yellow (end)."""
    stops = np.array([(40, 30, 120), (30, 140, 160), (90, 200, 80), (250, 220, 30)], dtype=np.float64)
    t = float(np.clip(t, 0.0, 1.0)) * (len(stops) - 1)
    i = min(int(t), len(stops) - 2)
    return tuple(int(v) for v in stops[i] + (stops[i + 1] - stops[i]) * (t - i))


@dataclass(frozen=True)
class Layout:
    """Which cells of the grid are drawn (the house: every known cell, the path and the target,
    plus a margin) and how big; `px` places a world point on the picture."""

    frame: GridFrame
    rows: tuple[int, int]
    cols: tuple[int, int]
    scale: int

    @classmethod
    def fit(cls, state: MapState, points: list[tuple[float, float]]) -> Layout:
        frame = GridFrame.from_info(state.grid_info)
        known = np.argwhere(state.grid.to_numpy() != CellState.UNKNOWN)
        cells = [known] if known.size else []
        if points:
            r, c = frame.to_cell(np.array([p[0] for p in points]), np.array([p[1] for p in points]))
            cells.append(np.stack([r, c], axis=1))
        both = np.concatenate(cells) if cells else np.array([[0, 0], [frame.rows - 1, frame.cols - 1]])
        pad = int(math.ceil(MARGIN_M / frame.resolution))
        r0, c0 = np.clip(both.min(axis=0) - pad, 0, None)
        r1 = min(int(both[:, 0].max()) + pad + 1, frame.rows)
        c1 = min(int(both[:, 1].max()) + pad + 1, frame.cols)
        r1, c1 = max(r1, int(r0) + 1), max(c1, int(c0) + 1)
        scale = max(1, min(8, MAX_SIDE_PX // max(r1 - r0, c1 - c0, 1)))
        return cls(frame, (int(r0), int(r1)), (int(c0), int(c1)), scale)

    @property
    def size(self) -> tuple[int, int]:
        return ((self.cols[1] - self.cols[0]) * self.scale, (self.rows[1] - self.rows[0]) * self.scale)

    def px(self, x: float, z: float) -> tuple[float, float]:
        """Pixel of world (x, z) on the map part of the picture; +z points up."""
        f = self.frame
        return ((x - f.origin_x) / f.resolution - self.cols[0]) * self.scale, \
            (self.rows[1] - (z - f.origin_z) / f.resolution) * self.scale


def render(state: MapState, trajectory: list[tuple[float, float]], footprints: list[np.ndarray],
           target: str, title: str, viewpoints: list[tuple[float, float]] | None = None) -> Image.Image:
    """The final map with a legend, cropped to the house, with a scale bar: grid, score map,
    frontiers, the target (ground truth and detected), the start, the viewpoints and the path
    coloured by time."""
    points = list(trajectory) + list(viewpoints or []) + [tuple(p) for f in footprints for p in f]
    layout = Layout.fit(state, points)
    (r0, r1), (c0, c1) = layout.rows, layout.cols
    grid = state.grid.to_numpy()
    rgb = np.empty((*grid.shape, 3), dtype=np.float64)
    rgb[grid == CellState.UNKNOWN] = UNKNOWN
    rgb[grid == CellState.FREE] = FREE
    rgb[grid == CellState.OCCUPIED] = OCCUPIED
    if state.score_map is not None:
        scores = state.score_map.to_numpy().astype(np.float64)
        top = float(np.nanmax(scores)) if scores.size else 0.0
        if top > 0:
            alpha = np.clip(np.nan_to_num(scores) / top, 0, 1)[..., None] * 0.6 * (grid == CellState.FREE)[..., None]
            rgb = rgb * (1 - alpha) + SCORE * alpha
    for frontier in state.frontiers:
        cells = frontier.cells.to_numpy().reshape(-1, 2)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < layout.frame.rows) & (cells[:, 1] >= 0) & (cells[:, 1] < layout.frame.cols)
        rgb[cells[inside, 0], cells[inside, 1]] = FRONTIER
    crop = rgb[r0:r1, c0:c1][::-1]  # row 0 is the smallest z: flip so +z points up, as on a map
    width, height = layout.size
    image = Image.fromarray(crop.astype(np.uint8)).resize((width, height), Image.NEAREST)
    draw = ImageDraw.Draw(image)
    px = layout.px
    for footprint in footprints:
        draw.polygon([px(x, z) for x, z in footprint], outline=TARGET, width=3)
    for instance in state.objects:
        if instance.label.strip().lower() == target.strip().lower():
            x, y = px(instance.position[0], instance.position[2])
            draw.line([(x - 7, y - 7), (x + 7, y + 7)], fill=DETECTED, width=3)
            draw.line([(x - 7, y + 7), (x + 7, y - 7)], fill=DETECTED, width=3)
    if trajectory:
        path = [px(x, z) for x, z in trajectory]
        for i in range(len(path) - 1):
            draw.line([path[i], path[i + 1]], fill=time_colour(i / max(len(path) - 2, 1)), width=3)
    small = _font(11)
    for number, (x, z) in enumerate(viewpoints or []):
        u, v = px(x, z)
        draw.ellipse([u - 6, v - 6, u + 6, v + 6], fill=VIEWPOINT, outline=(0, 0, 0), width=1)
        draw.text((u, v), str(number), fill=(0, 0, 0), font=_font(9), anchor="mm")
    if trajectory:
        for (u, v), colour, mark in ((path[0], START, "S"), (path[-1], (0, 0, 0), "E")):
            draw.ellipse([u - 7, v - 7, u + 7, v + 7], fill=colour, outline=(255, 255, 255), width=2)
            draw.text((u, v), mark, fill=(255, 255, 255), font=small, anchor="mm")
    _scale_bar(draw, layout, height)

    canvas = Image.new("RGB", (width + LEGEND_W, max(height, 420) + TITLE_H), (255, 255, 255))
    canvas.paste(image, (0, TITLE_H))
    out = ImageDraw.Draw(canvas)
    _title(out, title, width + LEGEND_W)
    _legend(out, width + 12, TITLE_H + 6, target)
    return canvas


def _title(draw: ImageDraw.ImageDraw, title: str, width: int) -> None:
    font = _font(13)
    words, lines, line = title.split(), [], ""
    for word in words:
        if line and draw.textlength(f"{line} {word}", font=font) > width - 8:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    lines.append(line)
    for i, text in enumerate(lines[:2]):
        draw.text((4, 3 + 17 * i), text, fill=(0, 0, 0), font=font)


def _scale_bar(draw: ImageDraw.ImageDraw, layout: Layout, height: int) -> None:
    metres_px = layout.scale / layout.frame.resolution
    length = next((m for m in (5, 2, 1, 0.5) if m * metres_px <= 0.3 * layout.size[0]), 0.5)
    x0, y = 10, height - 14
    x1 = x0 + length * metres_px
    draw.rectangle([x0 - 4, y - 18, x1 + 4, y + 6], fill=(255, 255, 255))
    draw.line([(x0, y), (x1, y)], fill=(0, 0, 0), width=3)
    for x in (x0, x1):
        draw.line([(x, y - 5), (x, y + 4)], fill=(0, 0, 0), width=2)
    draw.text(((x0 + x1) / 2, y - 4), f"{length:g} m", fill=(0, 0, 0), font=_font(11), anchor="mb")


def _legend(draw: ImageDraw.ImageDraw, x: int, y: int, target: str) -> None:
    font = _font(12)

    def swatch(colour, text: str, shape: str = "box") -> None:
        nonlocal y
        if shape == "box":
            draw.rectangle([x, y + 2, x + 16, y + 14], fill=colour, outline=(120, 120, 120))
        elif shape == "outline":
            draw.rectangle([x, y + 2, x + 16, y + 14], outline=colour, width=3)
        elif shape == "cross":
            draw.line([(x + 2, y + 2), (x + 14, y + 14)], fill=colour, width=3)
            draw.line([(x + 2, y + 14), (x + 14, y + 2)], fill=colour, width=3)
        else:
            draw.ellipse([x + 1, y + 1, x + 15, y + 15], fill=colour, outline=(0, 0, 0))
        draw.text((x + 24, y + 1), text, fill=(0, 0, 0), font=font)
        y += 22

    draw.text((x, y), "legend", fill=(0, 0, 0), font=_font(13))
    y += 22
    swatch(FREE, "free")
    swatch(OCCUPIED, "occupied")
    swatch(UNKNOWN, "unknown")
    swatch(tuple(int(v) for v in SCORE), "fused score (darker = higher)")
    swatch(FRONTIER, "frontier")
    swatch(TARGET, f"{target}: ground truth", "outline")
    swatch(DETECTED, f"{target}: detected", "cross")
    swatch(START, "S start, E end", "dot")
    swatch(VIEWPOINT, "viewpoint (number)", "dot")
    for i in range(16):  # the path's time scale
        draw.rectangle([x + i * 10, y + 2, x + i * 10 + 10, y + 12], fill=time_colour(i / 15))
    y += 16
    draw.text((x, y), "path: start", fill=(0, 0, 0), font=_font(11))
    draw.text((x + 160, y), "end", fill=(0, 0, 0), font=_font(11), anchor="ra")


def draw_episode(path: Path, state: MapState, result: NavigateResult, task: EpisodeTask, success: bool,
                 viewpoints: list[tuple[float, float]] | None = None) -> None:
    """Write the picture of one finished episode to `path`."""
    title = (f"{task.episode_id}  target {task.spec.target}  {'SUCCESS' if success else 'failure'} "
             f"({result.stop_reason}, {result.viewpoints} viewpoints, {result.path_length_m:.1f} m)")
    image = render(state, list(result.trajectory), target_footprints(task.house, task.spec.target_type),
                   task.spec.target, title, viewpoints)
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path)
