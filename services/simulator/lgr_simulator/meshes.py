"""Meshes for the objects of a house: which model draws an object, converted once, cached on disk.

Two sources: the Kenney Furniture Kit (`assets/furniture/`, CC0 GLB files: beds, sofas, toilets,
chairs, tables, kitchen units, lamps, ...) and the recipes of `shapes` for the small things the
kit lacks (plates, bottles, phones, pens, paintings). `MODELS` maps each ProcTHOR object type to
its candidate models; a type that is not there stays a box.

Each model is converted once into one OBJ file per material class (pybullet's visual shapes take
one colour per file, so colours survive as the parts' own colours), in pybullet's frame, centred
on its bounding box, with its front towards the ProcTHOR asset front (local +z, the side facing
away from the wall: measured on the houses of `data/houses/`, where the back (-z) of 81 of 82
paintings, 11 of 11 TVs and 9 of 12 beds touches a wall; Kenney models face glTF +z). The files
live under a cache directory in a folder keyed by the source's sha256 and the converter version,
written atomically, so processes can share it.

Per instance a model is chosen from the type's candidates by a hash of the house digest and the
instance id, among those that need the least distortion to fit the asset's box (a bunk bed does
not go into a low double bed's box), and scaled per axis to that box: the ground truth, the
collision model and the bumper (analytic, from the boxes; see `plan.py`) are unchanged.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import json
import logging
import os
import re
import tempfile
import threading
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from lgr_simulator.appearance import PALETTES

log = logging.getLogger(__name__)

CONVERTER_VERSION = "2"
"""Part of every cache key: bump it when the conversion changes."""
DISTORTION_SLACK = 0.25
"""Candidates within this much log-distortion of the best one are drawn from."""


def kit_dir() -> Path:
    return Path(str(resources.files("lgr_simulator") / "assets" / "furniture"))


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lgr" / "meshes"


MODELS: dict[str, tuple[str, ...]] = {
    # the furniture kit
    "Bed": ("kit/bedDouble", "kit/bedSingle", "kit/bedBunk"),
    "Toilet": ("kit/toilet", "kit/toiletSquare"),
    "Sofa": ("kit/loungeSofa", "kit/loungeDesignSofa", "kit/loungeSofaLong", "kit/loungeSofaCorner"),
    "Television": ("kit/televisionModern", "kit/televisionVintage"),
    "HousePlant": ("kit/pottedPlant", "kit/plantSmall1", "kit/plantSmall2", "kit/plantSmall3"),
    "Chair": ("kit/chair", "kit/chairCushion", "kit/chairModernCushion", "kit/chairModernFrameCushion",
              "kit/chairRounded", "kit/chairDesk"),
    "ArmChair": ("kit/loungeChair", "kit/loungeDesignChair", "kit/loungeChairRelax"),
    "DiningTable": ("kit/table", "kit/tableCloth", "kit/tableCross", "kit/tableCrossCloth", "kit/tableGlass",
                    "kit/tableRound"),
    "CoffeeTable": ("kit/tableCoffee", "kit/tableCoffeeGlass", "kit/tableCoffeeSquare", "kit/tableCoffeeGlassSquare"),
    "SideTable": ("kit/sideTable", "kit/sideTableDrawers", "kit/cabinetBed", "kit/cabinetBedDrawer",
                  "kit/cabinetBedDrawerTable"),
    "Desk": ("kit/desk", "kit/deskCorner"),
    "Dresser": ("kit/sideTableDrawers", "kit/cabinetBedDrawer", "kit/bathroomCabinetDrawer", "kit/bookcaseClosedDoors"),
    "TVStand": ("kit/cabinetTelevision", "kit/cabinetTelevisionDoors"),
    "ShelvingUnit": ("kit/bookcaseOpen", "kit/bookcaseOpenLow", "kit/bookcaseClosedWide"),
    "Fridge": ("kit/kitchenFridge", "kit/kitchenFridgeLarge", "kit/kitchenFridgeSmall", "kit/kitchenFridgeBuiltIn"),
    "CounterTop": ("kit/kitchenCabinet", "kit/kitchenCabinetDrawer", "kit/kitchenBar"),
    "Sink": ("kit/kitchenSink", "kit/bathroomSink", "kit/bathroomSinkSquare"),
    "Bathtub": ("kit/bathtub",),
    "WashingMachine": ("kit/washer", "kit/washerDryerStacked"),
    "Microwave": ("kit/kitchenMicrowave",),
    "Toaster": ("kit/toaster",),
    "CoffeeMachine": ("kit/kitchenCoffeeMachine",),
    "DeskLamp": ("kit/lampRoundTable", "kit/lampSquareTable"),
    "FloorLamp": ("kit/lampRoundFloor", "kit/lampSquareFloor"),
    "Laptop": ("kit/laptop",),
    "Pillow": ("kit/pillow", "kit/pillowBlue", "kit/pillowLong", "kit/pillowBlueLong"),
    "GarbageCan": ("kit/trashcan",),
    "Stool": ("kit/stoolBar", "kit/stoolBarSquare"),
    "Ottoman": ("kit/loungeSofaOttoman",),
    "TeddyBear": ("kit/bear",),
    "Box": ("kit/cardboardBoxClosed", "kit/cardboardBoxOpen"),
    "Mirror": ("kit/bathroomMirror",),
    # generated (shapes.py)
    "Book": ("gen/book",),
    "Painting": ("gen/painting",),
    "CellPhone": ("gen/phone",), "RemoteControl": ("gen/remote",), "CreditCard": ("gen/card",),
    "Newspaper": ("gen/newspaper",), "TissueBox": ("gen/tissue_box",), "DishSponge": ("gen/sponge",),
    "Cloth": ("gen/cloth",), "CD": ("gen/disc",),
    "Pencil": ("gen/pencil",), "Pen": ("gen/pen",), "BaseballBat": ("gen/bat",), "TennisRacket": ("gen/racket",),
    "Spoon": ("gen/spoon",), "Ladle": ("gen/spoon",), "Knife": ("gen/knife",), "ButterKnife": ("gen/knife",),
    "Fork": ("gen/turner",), "Spatula": ("gen/turner",),
    "Bowl": ("gen/bowl",), "Plate": ("gen/plate",), "Mug": ("gen/cup",), "Cup": ("gen/cup",), "Vase": ("gen/vase",),
    "Pan": ("gen/pan",), "Pot": ("gen/pan",), "Kettle": ("gen/kettle",),
    "WineBottle": ("gen/bottle",), "Bottle": ("gen/bottle",), "SoapBottle": ("gen/soap_bottle",),
    "SprayBottle": ("gen/spray_bottle",), "SaltShaker": ("gen/shaker",), "PepperShaker": ("gen/shaker",),
    "Candle": ("gen/candle",), "Statue": ("gen/statue",), "Watch": ("gen/watch",), "KeyChain": ("gen/key_chain",),
    "AlarmClock": ("gen/alarm_clock",), "Faucet": ("gen/faucet",),
    "Egg": ("gen/egg",), "Apple": ("gen/apple",), "Tomato": ("gen/tomato",), "Potato": ("gen/potato",),
    "Lettuce": ("gen/lettuce",), "Bread": ("gen/bread",), "BasketBall": ("gen/ball",),
    "ToiletPaper": ("gen/toilet_paper",), "PaperTowelRoll": ("gen/paper_towel",), "Plunger": ("gen/plunger",),
    "GarbageBag": ("gen/garbage_bag",), "DogBed": ("gen/dog_bed",), "LaundryHamper": ("gen/hamper",),
}
"""ProcTHOR object type -> candidate models ("kit/<file stem>" or "gen/<recipe>")."""

TURNABLE = frozenset({"kit/table", "kit/tableCloth", "kit/tableCross", "kit/tableCrossCloth", "kit/tableGlass",
                      "kit/tableRound", "kit/tableCoffee", "kit/tableCoffeeGlass", "kit/tableCoffeeSquare",
                      "kit/tableCoffeeGlassSquare", "kit/trashcan", "kit/stoolBar", "kit/stoolBarSquare",
                      "kit/pillow", "kit/pillowBlue", "kit/pillowLong", "kit/pillowBlueLong"}
                     | {m for models in MODELS.values() for m in models if m.startswith("gen/")} - {"gen/painting"})
"""Models with no front (or none that matters) that may turn 90 degrees to fit their box better."""
LIE_FLAT = frozenset({"kit/pillow", "kit/pillowBlue", "kit/pillowLong", "kit/pillowBlueLong"})
"""Kit models standing upright that ProcTHOR's assets lay down (its pillow boxes are flat)."""


# -- material classes of the kit's parts --------------------------------------------------------
_KIT_CLASS = {
    "carpet": "fabric", "carpetBlue": "fabric", "carpetWhite": "fabric_light", "carpetDarker": "fabric_dark",
    "wood": "wood", "woodDark": "wood_dark", "metal": "metal", "metalMedium": "metal", "metalLight": "metal_light",
    "metalDark": "metal_dark", "glass": "glass", "lamp": "lampshade", "plant": "plant", "fur": "fur",
    "_defaultMat": "metal_light",
}
_TYPE_CLASS = {
    # porcelain is "carpetWhite" in the kit; screens are "metalDark"
    "Toilet": {"carpetWhite": "ceramic"}, "Sink": {"carpetWhite": "ceramic"}, "Bathtub": {"carpetWhite": "ceramic"},
    "Television": {"metalDark": "screen"}, "Laptop": {"metalDark": "screen"},
    "Box": {"wood": "cardboard", "woodDark": "cardboard_dark"},
    "HousePlant": {"wood": "pot", "woodDark": "soil"},
    "Fridge": {"metal": "appliance", "metalLight": "appliance"},
    "WashingMachine": {"metal": "appliance", "metalLight": "appliance"},
    "Microwave": {"metal": "appliance"}, "Toaster": {"metal": "appliance"},
}


def material_class(object_type: str, material: str) -> str:
    """The palette class of a part: a kit part's from its material name (Blender suffix
    stripped), a generated part's is its material already."""
    override = _TYPE_CLASS.get(object_type, {}).get(material)
    if override:
        return override
    if material in PALETTES:
        return material
    return _KIT_CLASS.get(material, "plastic")


@dataclass(frozen=True)
class MeshPart:
    path: str
    """OBJ file, pybullet frame (z up), metres, centred on the model's box."""
    material: str
    """Material name (kit) or palette class (generated)."""
    color: tuple[float, float, float]
    """The model's own colour of the part (0..1)."""


@dataclass(frozen=True)
class Mesh:
    name: str
    parts: tuple[MeshPart, ...]
    extent: tuple[float, float, float]
    """Size of its box in Unity axes (x, y up, z)."""


@dataclass(frozen=True)
class Placement:
    """How one instance draws its model: scaled per axis to its box, maybe turned 90 degrees."""

    mesh: Mesh
    scale: tuple[float, float, float]
    """Per axis of the part files (bullet x, y, z = Unity x, z, y), applied before the turn."""
    turned: bool
    """Turned 90 degrees about the vertical (bullet (x, y) -> (-y, x))."""

    @property
    def key(self) -> str:
        return "-".join(f"{v:.5f}" for v in self.scale) + ("-t" if self.turned else "")


def instance_key(digest: str, instance_id: int, purpose: str) -> int:
    """A stable 64-bit number for one instance of one house (model choice, colours)."""
    return int.from_bytes(hashlib.blake2b(f"{digest}:{instance_id}:{purpose}".encode(), digest_size=8).digest(), "big")


class MeshLibrary:
    """Converts models on first use (to `cache_dir`), keeps them per process; thread-safe."""

    def __init__(self, cache_dir: Path | str | None = None) -> None:
        self.cache_dir = Path(cache_dir) if cache_dir else default_cache_dir()
        self._lock = threading.Lock()
        self._meshes: dict[str, Mesh | None] = {}

    @property
    def failures(self) -> int:
        """Models that could not be converted or read (their types are drawn as boxes)."""
        with self._lock:
            return sum(mesh is None for mesh in self._meshes.values())

    def mesh(self, name: str) -> Mesh | None:
        """The converted model, None when it cannot be (logged once)."""
        with self._lock:
            if name in self._meshes:
                return self._meshes[name]
        try:
            mesh = self._load(name)
        except Exception as exc:  # a broken or missing asset file: the type falls back to a box
            log.warning("mesh %s not available (%s: %s); drawing boxes instead", name, type(exc).__name__, exc)
            mesh = None
        with self._lock:
            self._meshes[name] = mesh
        return mesh

    def placement(self, object_type: str, size: tuple[float, float, float], key: int) -> Placement | None:
        """The model for an instance of `object_type` with box `size` (Unity x, y, z), chosen by `key`."""
        options = []
        for name in MODELS.get(object_type, ()):
            mesh = self.mesh(name)
            if mesh is None:
                continue
            for turned in (False, True) if name in TURNABLE else (False,):
                ex, ey, ez = mesh.extent
                if turned:
                    ex, ez = ez, ex
                s = np.array([size[0] / ex, size[1] / ey, size[2] / ez])
                distortion = float(np.max(np.abs(np.log(s) - np.log(s).mean())))
                # meshScale is in the part files' own axes: turned, local x carries the box's z.
                scale = (s[2], s[0], s[1]) if turned else (s[0], s[2], s[1])
                options.append((distortion, name, turned, tuple(float(v) for v in scale), mesh))
        if not options:
            return None
        best = min(o[0] for o in options)
        close = sorted((o for o in options if o[0] <= best + DISTORTION_SLACK), key=lambda o: (o[1], o[2]))
        _, _, turned, scale, mesh = close[key % len(close)]
        return Placement(mesh, scale, turned)

    def fitted_files(self, placement: Placement) -> list[str]:
        """The part files of a placement with its scale and turn baked in (written once).

        pybullet's EGL renderer keeps a mesh file's geometry from its first use, scale included:
        a second instance of the file at another scale would be drawn at the first one's size
        (measured: a painting 7 % too wide). So each (model, scale, turn) gets its own files, and
        pybullet always loads them at scale 1; the asset sizes are few, so the files are too."""
        files = []
        for index, part in enumerate(placement.mesh.parts):
            base = Path(part.path)
            fitted = base.parent / "fitted" / f"{base.stem}-{placement.key}.obj"
            if not fitted.exists():
                text = _fit_obj(base.read_text(encoding="utf-8"), placement.scale, placement.turned)
                fitted.parent.mkdir(exist_ok=True)
                handle, temporary = tempfile.mkstemp(prefix=fitted.name, dir=fitted.parent)
                with os.fdopen(handle, "w", encoding="utf-8") as out:
                    out.write(text)
                os.replace(temporary, fitted)
            files.append(str(fitted))
        return files

    # -- conversion ------------------------------------------------------------------------------
    def _load(self, name: str) -> Mesh:
        source, item = name.split("/", 1)
        if source == "kit":
            path = kit_dir() / f"{item}.glb"
            data = path.read_bytes()
        elif source == "gen":
            # Keyed by the recipes' source and the trimesh that builds them, found without importing
            # either (trimesh takes ~1.7 s to import).
            spec = importlib.util.find_spec("lgr_simulator.shapes")
            assert spec is not None and spec.origin
            data = Path(spec.origin).read_bytes() + item.encode() + importlib.metadata.version("trimesh").encode()
        else:
            raise KeyError(f"unknown model source {source!r}")
        folder = self.cache_dir / f"{source}-{item}-{hashlib.sha256(data).hexdigest()[:16]}-v{CONVERTER_VERSION}"
        meta = folder / "mesh.json"
        if not meta.exists():
            parts = _kit_parts(path, name in LIE_FLAT) if source == "kit" else _generated_parts(item)
            _write(folder, parts)
        info = json.loads(meta.read_text(encoding="utf-8"))
        return Mesh(name, tuple(MeshPart(str(folder / p["file"]), p["material"], tuple(p["color"]))
                                for p in info["parts"]), tuple(info["extent"]))


_LIBRARIES: dict[str, MeshLibrary] = {}
_LIBRARIES_LOCK = threading.Lock()


def library(cache_dir: str = "") -> MeshLibrary:
    """The process-wide library of one cache directory ("" = the default), shared by all worlds."""
    with _LIBRARIES_LOCK:
        found = _LIBRARIES.get(cache_dir)
        if found is None:
            found = _LIBRARIES[cache_dir] = MeshLibrary(cache_dir or None)
        return found


_RawPart = tuple[np.ndarray, np.ndarray, str, tuple[float, float, float], bool]
"""(vertices in the kit frame, faces, material, colour, smooth)."""


def _kit_parts(path: Path, lie_flat: bool = False) -> list[_RawPart]:
    import trimesh

    scene = trimesh.load(str(path), force="scene")
    groups: dict[str, list] = {}
    colors: dict[str, tuple[float, float, float]] = {}
    for geometry in scene.dump():
        material = getattr(geometry.visual, "material", None)
        name = re.sub(r"\.\d+$", "", getattr(material, "name", None) or "_defaultMat")
        factor = getattr(material, "baseColorFactor", None)
        if factor is not None and name not in colors:
            colors[name] = tuple(float(c) / 255.0 for c in np.asarray(factor)[:3])
        groups.setdefault(name, []).append(geometry)
    parts = []
    for name, geometries in groups.items():
        merged = trimesh.util.concatenate(geometries)
        vertices = np.asarray(merged.vertices, dtype=np.float64)
        if lie_flat:  # 90 degrees about x: its thin axis (z) becomes the height, its top faces +z
            vertices = np.column_stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]])
        parts.append((vertices, np.asarray(merged.faces), name,
                      colors.get(name, (0.8, 0.8, 0.8)), False))
    return parts


def _generated_parts(recipe: str) -> list[_RawPart]:
    from lgr_simulator import shapes

    if recipe not in shapes.RECIPES:
        raise KeyError(f"no recipe {recipe!r}")
    parts = []
    for mesh, material, smooth in shapes.RECIPES[recipe]():
        if mesh.is_watertight:
            mesh.fix_normals()
        parts.append((np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), material, (0.7, 0.7, 0.7),
                      smooth))
    return parts


def _write(folder: Path, parts: list[_RawPart]) -> None:
    """Centre the parts on their common box, turn them into pybullet's frame, write OBJ + json."""
    everything = np.concatenate([v for v, *_ in parts])
    low, high = everything.min(axis=0), everything.max(axis=0)
    center = (low + high) / 2
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=folder.parent))
    records = []
    for index, (vertices, faces, material, color, smooth) in enumerate(parts):
        v = vertices - center
        # glTF (x, y up, z front) -> Unity (-x, y, z) -> bullet (x_u, z_u, y_u): a proper rotation,
        # so windings and normals keep their sense.
        bullet = np.column_stack([-v[:, 0], v[:, 2], v[:, 1]])
        file = f"part{index}.obj"
        (staging / file).write_text(_obj_text(bullet, faces, smooth), encoding="utf-8")
        records.append({"file": file, "material": material, "color": [round(c, 4) for c in color]})
    extent = [float(e) for e in high - low]
    (staging / "mesh.json").write_text(json.dumps({"extent": extent, "parts": records}, indent=1), encoding="utf-8")
    try:
        os.replace(staging, folder)
    except OSError:  # another process wrote it first
        for child in staging.iterdir():
            child.unlink()
        staging.rmdir()


def _obj_text(vertices: np.ndarray, faces: np.ndarray, smooth: bool) -> str:
    """Wavefront OBJ with normals: one per face (flat, the kit's low-poly look) or per vertex."""
    lines = [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices]
    tri = vertices[faces]
    face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    lengths = np.linalg.norm(face_normals, axis=1, keepdims=True)
    keep = lengths[:, 0] > 1e-12
    faces, face_normals = faces[keep], face_normals[keep] / lengths[keep]
    if smooth:
        normals = np.zeros_like(vertices)
        np.add.at(normals, faces.ravel(), np.repeat(face_normals, 3, axis=0))
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in normals]
        lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in faces + 1]
    else:
        lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in face_normals]
        lines += [f"f {a}//{n} {b}//{n} {c}//{n}" for n, (a, b, c) in enumerate(faces + 1, start=1)]
    return "\n".join(lines) + "\n"


def _fit_obj(text: str, scale: tuple[float, float, float], turned: bool) -> str:
    """Scale an OBJ's vertices per axis (normals by the inverse), then turn it 90 degrees."""
    s = np.array(scale)
    lines = []
    for line in text.splitlines():
        if line.startswith("v ") or line.startswith("vn "):
            tag, *values = line.split()
            v = np.array([float(x) for x in values])
            if tag == "v":
                v = v * s
            else:
                v = v / s
                v = v / max(float(np.linalg.norm(v)), 1e-12)
            if turned:
                v = np.array([-v[1], v[0], v[2]])
            line = f"{tag} {v[0]:.5f} {v[1]:.5f} {v[2]:.5f}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def coverage(objects, library: MeshLibrary, digest: str, targets: tuple[str, ...]) -> dict[str, int]:
    """Counts of instances and of target instances drawn as meshes (for `lgr house coverage`)."""
    counts = {"instances": 0, "meshes": 0, "targets": 0, "target_meshes": 0}
    for obj in objects:
        drawn = library.placement(obj.object_type, obj.size, instance_key(digest, obj.instance_id, "model")) is not None
        counts["instances"] += 1
        counts["meshes"] += drawn
        if obj.object_type in targets:
            counts["targets"] += 1
            counts["target_meshes"] += drawn
    return counts
