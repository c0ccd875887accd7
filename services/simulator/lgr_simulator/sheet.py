"""A contact sheet of one capture: the 8 views' RGB, each with its depth and instance ids below."""

from __future__ import annotations

import numpy as np
from lgr_common import imaging
from lgr_common.messages import ViewsMessage
from PIL import Image, ImageDraw

COLUMNS = 4
LABEL_PX = 16
_DEPTH_STOPS = np.array([[0.99, 0.91, 0.15], [0.35, 0.78, 0.38], [0.13, 0.56, 0.55], [0.23, 0.32, 0.55],
                         [0.27, 0.0, 0.33]])
"""Near (yellow) to far (purple), viridis-like; no return is black."""


def depth_colors(depth_m: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    t = np.clip((np.nan_to_num(depth_m, nan=far_m) - near_m) / (far_m - near_m), 0, 1) * (len(_DEPTH_STOPS) - 1)
    low = np.floor(t).astype(int).clip(0, len(_DEPTH_STOPS) - 2)
    frac = (t - low)[..., None]
    rgb = _DEPTH_STOPS[low] * (1 - frac) + _DEPTH_STOPS[low + 1] * frac
    rgb[np.isnan(depth_m)] = 0
    return (rgb * 255).astype(np.uint8)


def instance_colors(ids: np.ndarray) -> np.ndarray:
    """A distinct colour per id (golden-ratio hues), 0 (structure) dark grey."""
    hue = (ids.astype(np.float64) * 0.618034) % 1.0
    k = np.stack([(5 + hue * 6) % 6, (3 + hue * 6) % 6, (1 + hue * 6) % 6], axis=-1)
    rgb = 0.9 - 0.65 * np.clip(np.minimum(k, 4 - k), 0, 1)
    rgb[ids == 0] = 0.15
    return (rgb * 255).astype(np.uint8)


def contact_sheet(message: ViewsMessage, title: str) -> Image.Image:
    """RGB tiles at full size, depth and instance ids at half size side by side below each."""
    first = imaging.decode_rgb(message.views[0].rgb)
    h, w = first.shape[:2]
    cell_w, cell_h = w, LABEL_PX + h + h // 2
    rows = -(-len(message.views) // COLUMNS)
    sheet = Image.new("RGB", (COLUMNS * cell_w, LABEL_PX + rows * cell_h), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    draw.text((4, 2), title, fill=(0, 0, 0))
    for n, view in enumerate(message.views):
        x0, y0 = (n % COLUMNS) * cell_w, LABEL_PX + (n // COLUMNS) * cell_h
        rgb = imaging.decode_rgb(view.rgb)
        depth = depth_colors(imaging.decode_depth(view.depth), view.intrinsics.depth_min_m, view.intrinsics.depth_max_m)
        ids = instance_colors(imaging.decode_instances(view.instances))
        draw.text((x0 + 4, y0 + 2), f"view {view.index}  heading {view.heading_deg:g} deg  "
                                    f"{len(view.instance_labels)} objects", fill=(0, 0, 0))
        sheet.paste(Image.fromarray(rgb), (x0, y0 + LABEL_PX))
        half = (w // 2, h // 2)
        sheet.paste(Image.fromarray(depth).resize(half, Image.NEAREST), (x0, y0 + LABEL_PX + h))
        sheet.paste(Image.fromarray(ids).resize(half, Image.NEAREST), (x0 + w // 2, y0 + LABEL_PX + h))
    return sheet
