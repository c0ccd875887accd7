"""How a house looks: per-instance colours, wall and floor colours, light. All seeded by the house.

Every choice is a function of the house digest and a name (instance id, room id, wall id), so the
same house renders the same pixels on every run, and two houses (or two instances of one type in
a house) differ. Colours come from palettes of plausible materials (fabric, wood, metal, ceramic,
...), one entry drawn per material class of an instance and jittered in hue, saturation and
value: a bed's frame and a chair's legs are both some wood, but not the same wood, and the type
of an object cannot be read off its colour.
"""

from __future__ import annotations

import colorsys
import hashlib
import math
import re
from dataclasses import dataclass

import numpy as np

RGB = tuple[float, float, float]


def _hex(*codes: str) -> tuple[RGB, ...]:
    return tuple(tuple(int(c[i:i + 2], 16) / 255 for i in (0, 2, 4)) for c in codes)  # type: ignore[misc]


PALETTES: dict[str, tuple[RGB, ...]] = {
    "fabric": _hex("b5423a", "3f5a8c", "5a7d62", "8a8c90", "c9b89a", "4a4b50", "c29a3d", "7d5574", "6e4a35", "2f6f78",
                   "9c6b4e", "a3a9b5", "56627a", "8f3f52"),
    "fabric_light": _hex("f2efe8", "e8e2d4", "dfe6ee", "e9e0e8", "f4f4f4", "d8d2c4", "e3ece3"),
    "fabric_dark": _hex("2f3440", "3b2f2f", "2e3b34", "45403a", "1f2a3a"),
    "wood": _hex("c59a6a", "8a5a3b", "d9b383", "9b4f32", "e9e5dc", "2b2724", "a8acaa", "b98b5e", "6b4a33"),
    "wood_dark": _hex("7a5236", "5a3a26", "8c6a4a", "3c2a1f", "b0a89a", "1e1b19"),
    "metal": _hex("c0c4c8", "8d9196", "45484c", "b8a06a", "d6d8da", "6d7176"),
    "metal_light": _hex("e6e8ea", "d2d6da", "f0ede6"),
    "metal_dark": _hex("303336", "45494d", "24262a", "3a3530"),
    "chrome": _hex("d8dcdf", "b9bec3", "c9b27a"),
    "brass": _hex("c9a64f", "b08d3a", "a8a8a8"),
    "appliance": _hex("f2f2f0", "d9dbdc", "b7babd", "3a3c3f", "e8e1d2"),
    "ceramic": _hex("f5f5f2", "eef1f4", "f1ece2", "e4e6e8"),
    "ceramic_colour": _hex("f5f5f2", "2f5d8a", "b84d3a", "d9b24c", "5b8a6b", "3b3b3f", "e7d7c1", "8fb3c7"),
    "glass": _hex("b9d3dc", "c8d8cf", "a9bcc7"),
    "glass_bottle": _hex("2f5b33", "6b3a1e", "c8d6d2", "3a2a20", "5a1f2a"),
    "screen": _hex("111315", "181a1e", "0d0f12"),
    "lampshade": _hex("f4ecd2", "efefef", "e3cfa8", "d8d2c8", "c7d6d9"),
    "plant": _hex("3f8c3a", "2e6e3c", "5a9a3a", "2d5e2a", "6aa055", "3c7a55"),
    "pot": _hex("b8623f", "e8e4dc", "3b3b3b", "c7a27a", "5c6f80"),
    "soil": _hex("4a3424", "3a2a1e"),
    "fur": _hex("8a5a3a", "c8a882", "6a4a3a", "e0d6c8"),
    "cardboard": _hex("b8915f", "a98253", "c4a06e"),
    "cardboard_dark": _hex("8a6a44", "7d5f3d"),
    "cardboard_print": _hex("5a8ac2", "e0b94a", "7bb37a", "d9d4cc", "c06a8a"),
    "plastic": _hex("d23c3c", "2f6fb8", "f0c030", "3aa35b", "f2f2f2", "2b2b2b", "8a4fb0", "f08a30", "60b8c8"),
    "plastic_dark": _hex("222426", "34373b", "1c1c1f", "484b50"),
    "cap": _hex("1f1f22", "c0c4c8", "b8292f", "f2f2f2", "2f6fb8"),
    "rubber": _hex("b3282d", "2a2a2a", "d07a2a"),
    "handle": _hex("222222", "6b4a33", "8a8f94", "b3282d"),
    "paper": _hex("f4f2ea", "efece2", "f8f8f6"),
    "ink": _hex("3a3a3a", "55585c", "2a2f3a"),
    "cover": _hex("8c2f2f", "2f4f8c", "2f6b4a", "c49a2f", "5a3a6b", "1f1f1f", "d9d2c4", "b85a2f"),
    "wax": _hex("f3eee0", "e9d9b0", "c94040", "efe6d8"),
    "egg": _hex("f2ede2", "d9b48c", "e6cfa8"),
    "apple": _hex("b8202a", "7ab83a", "c8382a", "d9c23a"),
    "tomato": _hex("d22a1f", "c8381f"),
    "potato": _hex("b08a5a", "9c7a4a", "c49a6a"),
    "bread": _hex("c8914f", "b07a3a", "d9a865"),
    "stem": _hex("4a3a20", "3a5a20"),
    "ball": _hex("d8692a", "c85a20"),
    "bag": _hex("1f2022", "2a2c2f", "3a3f46"),
    "sponge": _hex("e8c83a", "f0d860", "d9e84a"),
    "scourer": _hex("2f8a3f", "3a6fb0"),
    "leather": _hex("3a2a1f", "1f1f1f", "6b4a33"),
    "stone": _hex("b8b4aa", "8a8680", "d9d4c8"),
    "statue": _hex("e8e4da", "b08d3a", "5a5a5f", "8a6a4a"),
    "wicker": _hex("c8a870", "a88a55", "e0d6c0"),
    "frame": _hex("2b2724", "c59a6a", "e9e5dc", "b8a06a", "6b4a33", "8d9196"),
    "canvas": _hex("efe8d8", "2f3e5a", "c8b8a0", "8aa0b0", "e8d0b0", "3a4a3a", "d9c8e0"),
    "paint": _hex("c83a2f", "2f5aa0", "e0b030", "3a8a5a", "2a2a2a", "e86a8a", "5ab0c8", "8a5a3a", "f0f0e8"),
}
PALETTES["paint_2"] = PALETTES["paint"]

JITTER_HUE = 0.025
JITTER_SATURATION = 0.15
JITTER_VALUE = 0.12

WALL_PALETTE = _hex("e8e4dc", "dcd6c8", "c9d2d6", "e2d8c4", "d4dccb", "f0ece4", "cfc8c2", "b9c4c9", "e6d2c4")
FLOOR_PALETTES: dict[str, tuple[RGB, ...]] = {
    "wood": _hex("b08558", "8a6040", "c9a27a", "6e4e36", "a88d6a", "d2b48c"),
    "tile": _hex("cfcac2", "b8b4ae", "e0ddd6", "9a958e", "d6d0c4", "a8aeb2"),
    "carpet": _hex("8a8278", "6e7480", "a89c8a", "5a6a5e", "9c8a7a"),
    "stone": _hex("a8a298", "8c8a86", "c2bcb0"),
}
_FLOOR_WORDS = (("wood", ("wood", "oak", "parquet", "plank", "walnut", "pine", "cherry", "bamboo", "laminate")),
                ("tile", ("tile", "ceramic", "marble", "porcelain", "granite", "checker", "grid")),
                ("carpet", ("carpet", "rug", "fabric", "wool")),
                ("stone", ("stone", "concrete", "slate", "cement", "brick")))


def seeded(digest: str, *names: object) -> np.random.Generator:
    """A generator that depends only on the house digest and the names."""
    key = hashlib.blake2b(":".join([digest, *map(str, names)]).encode(), digest_size=16).digest()
    return np.random.default_rng(int.from_bytes(key, "big"))


def jitter(rgb: RGB, rng: np.random.Generator, amount: float = 1.0) -> RGB:
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    h = (h + amount * JITTER_HUE * rng.uniform(-1, 1)) % 1.0
    s = min(1.0, max(0.0, s * (1 + amount * JITTER_SATURATION * rng.uniform(-1, 1))))
    v = min(1.0, max(0.0, v * (1 + amount * JITTER_VALUE * rng.uniform(-1, 1))))
    return colorsys.hsv_to_rgb(h, s, v)


def part_colors(digest: str, instance_id: int, classes: list[str]) -> list[RGB]:
    """One colour per part: parts of one material class share it within an instance."""
    rng = seeded(digest, "colour", instance_id)
    chosen: dict[str, RGB] = {}
    out = []
    for material in classes:
        if material not in chosen:
            palette = PALETTES.get(material) or PALETTES["plastic"]
            chosen[material] = jitter(palette[int(rng.integers(len(palette)))], rng)
        out.append(chosen[material])
    return out


def box_color(digest: str, instance_id: int) -> RGB:
    """Objects still drawn as boxes: a colour of some everyday material, not one per type."""
    rng = seeded(digest, "box", instance_id)
    material = ("wood", "plastic", "metal", "ceramic_colour", "fabric")[int(rng.integers(5))]
    palette = PALETTES[material]
    return jitter(palette[int(rng.integers(len(palette)))], rng)


def wall_color(digest: str, wall_key: str, given: RGB | None) -> RGB:
    """The house file's wall colour where it gives one, else a paint from the palette."""
    if given is not None:
        return given
    rng = seeded(digest, "wall", wall_key)
    return jitter(WALL_PALETTE[int(rng.integers(len(WALL_PALETTE)))], rng, 0.5)


def floor_kind(material: str) -> str | None:
    words = re.sub(r"(?<=[a-z])(?=[A-Z])", " ", material).lower()
    for kind, keys in _FLOOR_WORDS:
        if any(k in words for k in keys):
            return kind
    return None


def floor_color(digest: str, room_id: str, material: str) -> RGB:
    """A floor of the kind its material names (wood, tile, carpet, stone), else any kind."""
    rng = seeded(digest, "floor", room_id)
    kind = floor_kind(material) or ("wood", "tile", "carpet", "stone")[int(rng.integers(4))]
    palette = FLOOR_PALETTES[kind]
    return jitter(palette[int(rng.integers(len(palette)))], rng, 0.6)


@dataclass(frozen=True)
class Lighting:
    direction: tuple[float, float, float]
    """Towards the light, pybullet frame (z up)."""
    gain: float
    """Brightness of the whole image (pybullet's EGL renderer takes a direction only, so
    intensity is applied to the rendered RGB, the same way for both renderers)."""


def lighting(digest: str) -> Lighting:
    """Light from above at 40-75 degrees elevation, any azimuth, gain 0.85-1.1, per house."""
    rng = seeded(digest, "light")
    azimuth = rng.uniform(0, 2 * math.pi)
    elevation = math.radians(rng.uniform(40, 75))
    direction = (math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth), math.sin(elevation))
    return Lighting(direction, float(rng.uniform(0.85, 1.1)))


def apply_gain(rgb: np.ndarray, gain: float) -> np.ndarray:
    if gain == 1.0:
        return rgb
    return np.clip(rgb.astype(np.float32) * np.float32(gain) + np.float32(0.5), 0, 255).astype(np.uint8)
