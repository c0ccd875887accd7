"""Generated meshes for the small household objects the furniture kit has no model of.

The Kenney Furniture Kit draws furniture; ProcTHOR houses also hold plates, bottles, phones,
pens and paintings, which would otherwise stay boxes. Each recipe here builds one from a few
primitives (surfaces of revolution, boxes, spheres): a bottle with a neck and a cap, a plate with
a rim, a phone with a screen, a framed picture. They are shapes, not scans: coarse but with the
silhouette and the parts (and so the colours) of the thing.

A recipe returns its parts as (mesh, material class, smooth) in the kit's own frame (glTF: y up,
right-handed, front towards +z), at any scale: `meshes` converts them like a kit model and
scales each instance to its asset's box. The material class names a palette of `appearance`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import trimesh

Part = tuple[trimesh.Trimesh, str, bool]
"""(mesh, material class, smooth shading)."""

_SECTIONS = 20
_Y_UP = trimesh.transformations.rotation_matrix(-math.pi / 2, [1, 0, 0])
"""Z-up (trimesh.creation) to y-up (the kit's frame)."""


def _lathe(profile: list[tuple[float, float]], sections: int = _SECTIONS) -> trimesh.Trimesh:
    """A surface of revolution about the vertical axis from (radius, height) points."""
    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)
    mesh.apply_transform(_Y_UP)
    return mesh


def _box(size: tuple[float, float, float], center: tuple[float, float, float] = (0, 0, 0)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=size, transform=trimesh.transformations.translation_matrix(center))


def _sphere(radius: float, center=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0)) -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    mesh.apply_scale(scale)
    mesh.apply_translation(center)
    return mesh


def _cylinder(radius: float, y0: float, y1: float, x: float = 0.0, z: float = 0.0, sections: int = _SECTIONS):
    return _lathe([(0, y0), (radius, y0), (radius, y1), (0, y1)], sections).apply_translation((x, 0, z))


def _along_z(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Lay a vertical shape down along z (pens, bats, cutlery lie on tables)."""
    return mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))


# -- round things ------------------------------------------------------------------------------
def bottle() -> list[Part]:
    body = _lathe([(0, 0), (0.36, 0), (0.38, 0.05), (0.38, 0.55), (0.3, 0.68), (0.13, 0.78), (0.12, 0.92), (0, 0.92)])
    return [(body, "glass_bottle", True), (_cylinder(0.135, 0.9, 1.0), "cap", True)]


def soap_bottle() -> list[Part]:
    body = _lathe([(0, 0), (0.42, 0), (0.45, 0.08), (0.45, 0.6), (0.3, 0.72), (0.12, 0.74), (0, 0.74)])
    pump = [_cylinder(0.1, 0.72, 0.9), _box((0.08, 0.06, 0.3), (0, 0.9, 0.12))]
    return [(body, "plastic", True), (trimesh.util.concatenate(pump), "cap", False)]


def spray_bottle() -> list[Part]:
    body = _lathe([(0, 0), (0.35, 0), (0.37, 0.06), (0.37, 0.58), (0.16, 0.66), (0, 0.66)])
    head = [_cylinder(0.16, 0.64, 0.78), _box((0.18, 0.16, 0.42), (0, 0.84, 0.12)),
            _box((0.07, 0.2, 0.06), (0, 0.68, 0.22))]
    return [(body, "plastic", True), (trimesh.util.concatenate(head), "cap", False)]


def shaker() -> list[Part]:
    body = _lathe([(0, 0), (0.4, 0), (0.42, 0.05), (0.36, 0.7), (0, 0.7)])
    cap = _lathe([(0, 0.68), (0.37, 0.68), (0.38, 0.85), (0.3, 0.95), (0, 0.97)])
    return [(body, "glass", True), (cap, "metal", True)]


def candle() -> list[Part]:
    wax = _lathe([(0, 0), (0.45, 0), (0.45, 0.9), (0.4, 0.93), (0, 0.93)])
    return [(wax, "wax", True), (_cylinder(0.04, 0.92, 1.0), "metal_dark", False)]


def vase() -> list[Part]:
    body = _lathe([(0, 0), (0.3, 0), (0.45, 0.25), (0.42, 0.55), (0.22, 0.82), (0.25, 1.0), (0.2, 1.0), (0.17, 0.85),
                   (0, 0.8)])
    return [(body, "ceramic_colour", True)]


def bowl() -> list[Part]:
    shell = _lathe([(0, 0), (0.3, 0), (0.38, 0.05), (0.48, 0.4), (0.5, 1.0), (0.45, 1.0), (0.42, 0.45), (0.3, 0.18),
                    (0, 0.16)], 24)
    return [(shell, "ceramic_colour", True)]


def plate() -> list[Part]:
    shell = _lathe([(0, 0), (0.3, 0), (0.34, 0.35), (0.5, 0.85), (0.5, 1.0), (0.46, 1.0), (0.32, 0.6), (0, 0.55)], 24)
    return [(shell, "ceramic", True)]


def cup() -> list[Part]:
    shell = _lathe([(0, 0), (0.36, 0), (0.4, 0.1), (0.42, 1.0), (0.37, 1.0), (0.35, 0.15), (0, 0.12)])
    handle = trimesh.creation.torus(0.2, 0.05, major_sections=16, minor_sections=6)
    handle.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    handle.apply_translation((0.45, 0.5, 0))
    return [(shell, "ceramic_colour", True), (handle, "ceramic_colour", True)]


def egg() -> list[Part]:
    profile = [(0.5 * math.sin(t) * (1 - 0.12 * math.cos(t)), 0.5 - 0.5 * math.cos(t))
               for t in np.linspace(0, math.pi, 14)]
    return [(_lathe(profile), "egg", True)]


def round_fruit(kind: str) -> Callable[[], list[Part]]:
    def build() -> list[Part]:
        profile = [(0.5 * math.sin(t) * (1 + 0.06 * math.sin(2 * t)), 0.5 - 0.48 * math.cos(t))
                   for t in np.linspace(0, math.pi, 14)]
        stem = _cylinder(0.03, 0.9, 1.04, sections=6)
        return [(_lathe(profile), kind, True), (stem, "stem", False)]
    return build


def potato() -> list[Part]:
    body = _sphere(0.5, scale=(1.0, 0.62, 0.72))
    rng = np.random.default_rng(3)  # a fixed lumpy shape, colour varies per instance
    body.vertices *= 1 + 0.06 * rng.standard_normal((len(body.vertices), 1))
    return [(body, "potato", True)]


def lettuce() -> list[Part]:
    leaves = [_sphere(0.45, (0, 0.45, 0), (1.0, 0.9, 1.0)), _sphere(0.3, (0.2, 0.55, 0.1)),
              _sphere(0.3, (-0.2, 0.5, -0.1))]
    return [(trimesh.util.concatenate(leaves), "plant", True)]


def bread() -> list[Part]:
    loaf = trimesh.creation.capsule(height=1.0, radius=0.45, count=(12, 12))
    loaf.apply_scale((1.0, 1.0, 0.8))
    return [(_along_z(loaf), "bread", True)]


def ball() -> list[Part]:
    return [(_sphere(0.5), "ball", True)]


def roll(core: str) -> Callable[[], list[Part]]:
    def build() -> list[Part]:
        outer = _lathe([(0.2, 0), (0.5, 0), (0.5, 1.0), (0.2, 1.0), (0.2, 0)], 24)
        tube = _lathe([(0.14, -0.01), (0.2, -0.01), (0.2, 1.01), (0.14, 1.01), (0.14, -0.01)], 16)
        return [(outer, "paper", True), (tube, core, True)]
    return build


def plunger() -> list[Part]:
    cup = _lathe([(0, 0.28), (0.35, 0.28), (0.5, 0.05), (0.5, 0), (0.15, 0.0), (0.1, 0.3), (0, 0.32)])
    return [(cup, "rubber", True), (_cylinder(0.06, 0.3, 1.0, sections=10), "wood", True)]


def garbage_bag() -> list[Part]:
    body = _lathe([(0, 0), (0.4, 0), (0.5, 0.25), (0.46, 0.65), (0.15, 0.85), (0.08, 0.9), (0, 0.9)])
    tie = _lathe([(0, 0.88), (0.12, 0.88), (0.2, 1.0), (0, 1.0)], 8)
    return [(body, "bag", True), (tie, "bag", False)]


def pan() -> list[Part]:
    shell = _lathe([(0, 0), (0.3, 0), (0.33, 0.02), (0.35, 0.3), (0.33, 0.3), (0.31, 0.05), (0, 0.04)], 24)
    handle = _box((0.06, 0.05, 0.36), (0, 0.25, 0.5))
    return [(shell, "metal_dark", True), (handle, "handle", False)]


def kettle() -> list[Part]:
    body = _lathe([(0, 0), (0.38, 0), (0.42, 0.35), (0.35, 0.7), (0.12, 0.8), (0, 0.8)])
    lid = _cylinder(0.05, 0.78, 0.88, sections=8)
    handle = trimesh.creation.torus(0.25, 0.04, major_sections=16, minor_sections=6)
    handle.apply_translation((0, 0.75, 0))
    spout = _box((0.08, 0.08, 0.3), (0, 0.45, 0.45))
    return [(body, "metal", True), (trimesh.util.concatenate([lid, handle, spout]), "handle", False)]


def disc() -> list[Part]:
    shell = _lathe([(0.06, 0), (0.5, 0), (0.5, 1.0), (0.06, 1.0), (0.06, 0)], 24)
    return [(shell, "metal_light", True)]


def dog_bed() -> list[Part]:
    base = _lathe([(0, 0), (0.48, 0), (0.5, 0.3), (0, 0.3)], 20)
    rim = trimesh.creation.torus(0.4, 0.1, major_sections=20, minor_sections=8)
    rim.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    rim.vertices[:, 1] *= 2.0
    rim.apply_translation((0, 0.3, 0))
    return [(base, "fabric", True), (rim, "fabric_light", True)]


def statue() -> list[Part]:
    plinth = _box((0.8, 0.15, 0.8), (0, 0.075, 0))
    figure = _lathe([(0, 0.15), (0.25, 0.15), (0.3, 0.45), (0.2, 0.7), (0.12, 0.75), (0, 0.75)])
    head = _sphere(0.14, (0, 0.86, 0))
    return [(plinth, "stone", False), (trimesh.util.concatenate([figure, head]), "statue", True)]


def hamper() -> list[Part]:
    shell = _lathe([(0, 0), (0.4, 0), (0.5, 1.0), (0.46, 1.0), (0.36, 0.05), (0, 0.05)], 16)
    return [(shell, "wicker", True)]


def bat() -> list[Part]:
    body = _lathe([(0, 0), (0.3, 0), (0.33, 0.04), (0.15, 0.08), (0.14, 0.4), (0.35, 0.85), (0.38, 0.95), (0.3, 1.0),
                   (0, 1.0)], 12)
    return [(_along_z(body), "wood", True)]


def pen() -> list[Part]:
    barrel = _lathe([(0, 0.0), (0.05, 0.12), (0.45, 0.2), (0.5, 0.25), (0.5, 0.92), (0.45, 1.0), (0, 1.0)], 8)
    tip = _lathe([(0, -0.02), (0.06, 0.12), (0, 0.12)], 6)
    return [(_along_z(barrel), "plastic", False), (_along_z(tip), "metal_dark", False)]


def pencil() -> list[Part]:
    wood = _lathe([(0, 0.0), (0.15, 0.05), (0.5, 0.14), (0.5, 0.9), (0, 0.9)], 6)
    end = _cylinder(0.5, 0.9, 1.0, sections=6)
    return [(_along_z(wood), "paint", False), (_along_z(end), "rubber", False)]


# -- flat things ---------------------------------------------------------------------------------
def phone() -> list[Part]:
    return [(_box((1.0, 0.8, 1.0), (0, 0.4, 0)), "metal_dark", False),
            (_box((0.86, 0.1, 0.86), (0, 0.82, 0.0)), "screen", False)]


def remote() -> list[Part]:
    buttons = [_box((0.2, 0.2, 0.06), (x, 0.9, z)) for x in (-0.25, 0.25) for z in np.linspace(-0.35, 0.3, 5)]
    return [(_box((1.0, 0.8, 1.0), (0, 0.4, 0)), "plastic_dark", False),
            (trimesh.util.concatenate(buttons), "plastic", False)]


def card() -> list[Part]:
    return [(_box((1.0, 0.9, 1.0), (0, 0.45, 0)), "plastic", False),
            (_box((1.0, 0.1, 0.15), (0, 0.95, -0.3)), "metal_dark", False)]


def newspaper() -> list[Part]:
    columns = [_box((0.22, 0.1, 0.7), (x, 0.95, 0.05)) for x in (-0.3, 0.0, 0.3)]
    headline = _box((0.8, 0.1, 0.1), (0, 0.95, -0.4))
    return [(_box((1.0, 0.9, 1.0), (0, 0.45, 0)), "paper", False),
            (trimesh.util.concatenate([*columns, headline]), "ink", False)]


def tissue_box() -> list[Part]:
    tissue = _sphere(0.18, (0, 0.85, 0), (1.4, 1.0, 0.8))
    return [(_box((1.0, 0.8, 1.0), (0, 0.4, 0)), "cardboard_print", False), (tissue, "paper", True)]


def sponge() -> list[Part]:
    return [(_box((1.0, 0.7, 1.0), (0, 0.35, 0)), "sponge", False),
            (_box((1.0, 0.3, 1.0), (0, 0.85, 0)), "scourer", False)]


def book() -> list[Part]:
    """A book lying flat: hard covers round a block of pages, the spine at -x."""
    covers = [_box((1.0, 0.12, 1.0), (0, 0.06, 0)), _box((1.0, 0.12, 1.0), (0, 0.94, 0)),
              _box((0.08, 1.0, 1.0), (-0.46, 0.5, 0))]
    pages = _box((0.9, 0.76, 0.94), (0.03, 0.5, 0))
    return [(trimesh.util.concatenate(covers), "cover", False), (pages, "paper", False)]


def cloth() -> list[Part]:
    return [(_box((1.0, 1.0, 1.0), (0, 0.5, 0)), "fabric", False)]


def painting() -> list[Part]:
    """A framed picture hanging on a wall: back towards -z, the picture on +z."""
    t = 0.08
    frame = [_box((1.0, t, 1.0), (0, 0.5 - t / 2, 0)), _box((1.0, t, 1.0), (0, -0.5 + t / 2, 0)),
             _box((t, 1.0, 1.0), (0.5 - t / 2, 0, 0)), _box((t, 1.0, 1.0), (-0.5 + t / 2, 0, 0))]
    canvas = _box((1.0 - 2 * t, 1.0 - 2 * t, 0.5), (0, 0, -0.2))
    # An abstract picture: a few coloured blocks on the canvas, in two colours besides the ground.
    blocks_a = [_box((0.35, 0.3, 0.1), (-0.15, 0.15, 0.1)), _box((0.2, 0.45, 0.1), (0.25, -0.1, 0.1))]
    blocks_b = [_box((0.5, 0.15, 0.1), (0.0, -0.25, 0.11)), _box((0.15, 0.15, 0.1), (0.2, 0.25, 0.11))]
    return [(trimesh.util.concatenate(frame), "frame", False), (canvas, "canvas", False),
            (trimesh.util.concatenate(blocks_a), "paint", False),
            (trimesh.util.concatenate(blocks_b), "paint_2", False)]


def watch() -> list[Part]:
    strap = _box((0.3, 0.3, 1.0), (0, 0.15, 0))
    face = _cylinder(0.38, 0.2, 0.6)
    glass = _cylinder(0.3, 0.6, 0.65)
    return [(strap, "leather", False), (face, "metal", True), (glass, "screen", True)]


def key_chain() -> list[Part]:
    ring = trimesh.creation.torus(0.2, 0.05, major_sections=16, minor_sections=6)
    ring.apply_translation((0, 0.5, -0.25))
    key = [_box((0.18, 0.4, 0.5), (0, 0.5, 0.2)), _box((0.3, 0.4, 0.25), (0, 0.5, -0.1))]
    return [(ring, "metal", True), (trimesh.util.concatenate(key), "brass", False)]


def utensil(head: str) -> Callable[[], list[Part]]:
    """Spoon, fork, knife, spatula, ladle: a handle along z and a head at +z."""
    def build() -> list[Part]:
        handle = _box((0.25, 0.3, 0.6), (0, 0.5, -0.2))
        if head == "bowl":
            tip = _sphere(0.5, (0, 0.5, 0.3), (0.9, 0.5, 0.85))
        elif head == "blade":
            tip = _box((0.45, 0.2, 0.5), (0, 0.5, 0.35))
        else:  # flat turner or fork head
            tip = _box((1.0, 0.15, 0.4), (0, 0.5, 0.3))
        return [(handle, "handle", False), (tip, "metal", head == "bowl")]
    return build


def racket() -> list[Part]:
    head = trimesh.creation.torus(0.4, 0.05, major_sections=20, minor_sections=6)
    head.apply_scale((0.8, 1.0, 1.0))
    head.apply_translation((0, 0, 0.45))
    strings = _box((0.5, 0.02, 0.6), (0, 0, 0.45))
    handle = _box((0.12, 0.1, 0.5), (0, 0, -0.25))
    return [(head, "paint", True), (strings, "fabric_light", False), (handle, "handle", False)]


def faucet() -> list[Part]:
    base = _cylinder(0.25, 0.0, 0.15)
    riser = _cylinder(0.12, 0.1, 0.8)
    spout = _box((0.2, 0.16, 0.75), (0, 0.78, 0.3))
    lever = _box((0.08, 0.1, 0.4), (0, 0.9, -0.1))
    return [(trimesh.util.concatenate([base, riser, spout, lever]), "chrome", True)]


def alarm_clock() -> list[Part]:
    body = _box((1.0, 0.75, 1.0), (0, 0.375, 0))
    face = _box((0.8, 0.5, 0.05), (0, 0.4, 0.52))
    bells = [_sphere(0.15, (x, 0.82, 0)) for x in (-0.3, 0.3)]
    return [(body, "plastic", False), (face, "screen", False), (trimesh.util.concatenate(bells), "metal", True)]


RECIPES: dict[str, Callable[[], list[Part]]] = {
    "bottle": bottle, "soap_bottle": soap_bottle, "spray_bottle": spray_bottle, "shaker": shaker, "candle": candle,
    "vase": vase, "bowl": bowl, "plate": plate, "cup": cup, "egg": egg, "apple": round_fruit("apple"),
    "tomato": round_fruit("tomato"), "potato": potato, "lettuce": lettuce, "bread": bread, "ball": ball,
    "toilet_paper": roll("cardboard"), "paper_towel": roll("cardboard"), "plunger": plunger,
    "garbage_bag": garbage_bag, "pan": pan, "kettle": kettle, "disc": disc, "dog_bed": dog_bed, "statue": statue,
    "hamper": hamper, "bat": bat, "pen": pen, "pencil": pencil, "phone": phone, "remote": remote, "card": card,
    "newspaper": newspaper, "book": book, "tissue_box": tissue_box, "sponge": sponge, "cloth": cloth,
    "painting": painting,
    "watch": watch, "key_chain": key_chain, "spoon": utensil("bowl"), "knife": utensil("blade"),
    "turner": utensil("flat"), "racket": racket, "faucet": faucet, "alarm_clock": alarm_clock,
}
