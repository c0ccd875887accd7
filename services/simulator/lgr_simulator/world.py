"""The pybullet world of one house: bodies built once, rendered from any camera pose.

Axes: pybullet is z-up and right-handed; the house is Unity's x, z horizontal, y up. The private
mapping Unity (x, y, z) -> bullet (x, z, y) swaps two axes, which also turns Unity's left-handed
frame into bullet's right-handed one, so a camera built from `lgr_common.geometry.camera_to_world`
renders exactly what that transform says (x right, y down, z forward in the image).

The whole house is one multibody (a few for big houses) whose links are the wall pieces, the
floors and one link per object (its mesh or its box): one draw list instead of hundreds of
bodies (measured about 1.7x faster with EGL on the 4-room house). Segmentation reads (body, link
index + 1) from the mask and maps it to instance ids.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import itertools
import logging
import math
import os
import sys
import tempfile
import threading
import weakref
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pybullet
from lgr_common.geometry import camera_to_world
from lgr_common.messages import Intrinsics
from pybullet_utils import bullet_client

from lgr_simulator import appearance, meshes, planar, sensor
from lgr_simulator.config import RenderConfig, SimulatorConfig
from lgr_simulator.house import House

log = logging.getLogger(__name__)

NEAR_M = 0.1
FAR_M = 60.0
"""Clip planes. Depth precision goes with the near plane (EGL's buffer is ~1 cm off at 6 m with
0.02, ~1 mm at 5 m with 0.1), and the robot's body keeps everything farther than its radius.
Far lies beyond any house so RGB shows whole rooms; depth past the sensor's range is no return."""
FLOOR_THICKNESS_M = 0.02
LINKS_PER_BODY = 250


@dataclass(frozen=True)
class Frame:
    """One rendered view, decoded: RGB, metric depth along the optical axis, instance ids."""

    rgb: np.ndarray
    """(H, W, 3) uint8."""
    depth_m: np.ndarray
    """(H, W) float32; NaN outside the sensor's range (no return)."""
    instances: np.ndarray
    """(H, W) uint16; 0 = structure or background."""
    camera_to_world: np.ndarray
    """4x4, OpenCV camera -> world."""


def intrinsics_of(render: RenderConfig) -> Intrinsics:
    return Intrinsics.from_hfov(render.width, render.height, render.hfov_deg,
                                depth_min_m=render.depth_min_m, depth_max_m=render.depth_max_m)


_LIBC = ctypes.CDLL(None)
_FDS = threading.Lock()
"""File descriptors 1 and 2 are the process's: one redirection at a time (robots run on threads)."""
_EGL_CURRENT = threading.local()
"""`.world`: a weak reference to the World whose EGL context is current on this thread. The
plugin makes its context current only when it loads, and unloading one releases the thread's
context, so only the last EGL World a thread loaded, while it stays open, renders right: a new
EGL World closes the thread's previous one first."""


@contextlib.contextmanager
def native_output_logged(what: str = "pybullet") -> Iterator[None]:
    """pybullet and its EGL plugin print banners with C printf on fd 1 and fd 2 (`argv[0]=` on
    connecting, `GL_RENDERER=...` on loading, `ven = Mesa/X.org` on the first renders): send both
    into a temporary file meanwhile and log what it caught at debug level, so none of it reaches
    the user's terminal (stdout carries the JSON lines of `make bench`, stderr the progress bar)."""
    with _FDS, tempfile.TemporaryFile() as capture:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        try:
            os.dup2(capture.fileno(), 1)
            os.dup2(capture.fileno(), 2)
            yield
        finally:
            _LIBC.fflush(None)
            for fd, copy in zip((1, 2), saved):
                os.dup2(copy, fd)
                os.close(copy)
            capture.seek(0)
            text = capture.read().decode(errors="replace").strip()
            if text:
                log.debug("%s printed: %s", what, " | ".join(text.splitlines()))


def _to_bullet(x: float, y: float, z: float) -> tuple[float, float, float]:
    return x, z, y


def _yaw_quaternion(yaw_deg: float) -> tuple[float, float, float, float]:
    # Unity yaw turns +z towards +x: in bullet (x, y=z_unity) that is a turn of -yaw about +z.
    half = -math.radians(yaw_deg) / 2
    return 0.0, 0.0, math.sin(half), math.cos(half)


class World:
    """The rendered house of one robot: its own pybullet client (DIRECT), EGL when it loads.

    A pybullet client and its EGL context belong to the thread that made them: use a World
    from one thread only."""

    def __init__(self, house: House, config: SimulatorConfig) -> None:
        self.house = house
        self.closed = False
        self.render_config = config.render
        self.intrinsics = intrinsics_of(config.render)
        with native_output_logged():
            self.client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self.renderer = self._load_renderer(config.render.renderer)
        self.lighting = appearance.lighting(house.digest)
        self.mesh_count = 0
        """Objects drawn with a mesh (the others are boxes)."""
        self._lookup = self._build(config)
        w, h, render = config.render.width, config.render.height, config.render
        f = w / (2 * math.tan(math.radians(render.hfov_deg) / 2))
        vfov = math.degrees(2 * math.atan(h / (2 * f)))
        projection = list(self.client.computeProjectionMatrixFOV(vfov, w / h, NEAR_M, FAR_M))
        if self.renderer == "tiny":
            # The tiny renderer samples pixel corners, EGL (and our intrinsics) pixel centres
            # (col + 0.5, row + 0.5): shift its image plane by half a pixel (column-major
            # matrix: entries [8], [9] offset x and y in clip space).
            projection[8] += 1.0 / w
            projection[9] += 1.0 / h
        self._projection = projection

    def _load_renderer(self, choice: str) -> str:
        if choice == "tiny":
            return "tiny"
        spec = importlib.util.find_spec("eglRenderer")  # the plugin pybullet's wheel ships
        plugin = -1
        previous = getattr(_EGL_CURRENT, "world", lambda: None)()
        if previous is not None:  # another robot's world on this thread: it rebuilds when it renders again
            log.info("closing the EGL world of %s: one EGL world per thread", previous.house.house_id)
            previous.close()
        if spec is not None and spec.origin:
            with native_output_logged("EGL plugin"):
                plugin = self.client.loadPlugin(spec.origin, "_eglRendererPlugin")
        if plugin < 0:
            log.warning("EGL renderer plugin did not load; using the tiny renderer")
            return "tiny"
        _EGL_CURRENT.world = weakref.ref(self)
        return "egl"

    def _build(self, config: SimulatorConfig) -> np.ndarray:
        """Create the house's bodies; returns lookup[body, link index + 1] = instance id."""
        shapes: list[tuple[int, tuple[float, float, float], tuple[float, float, float, float]]] = []
        instance_of_link: list[int] = []
        c = self.client

        def box(center_unity, size_unity, yaw_deg, rgb, instance_id):
            half = (size_unity[0] / 2, size_unity[2] / 2, size_unity[1] / 2)
            shape = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[*rgb, 1.0])
            shapes.append((shape, _to_bullet(*center_unity), _yaw_quaternion(yaw_deg)))
            instance_of_link.append(instance_id)

        digest = self.house.digest
        for room in self.house.rooms:
            color = appearance.floor_color(digest, room.id, room.floor_material)
            for x0, x1, z0, z1 in planar.slabs(room.polygon):
                # The floor's top face at y = 0 (EGL cannot draw meshes given as vertex lists).
                box(((x0 + x1) / 2, -FLOOR_THICKNESS_M / 2, (z0 + z1) / 2),
                    (x1 - x0, FLOOR_THICKNESS_M, z1 - z0), 0.0, color, 0)
        thickness = config.wall_thickness_m
        for wall in self.house.walls:
            rgb = appearance.wall_color(digest, wall.ids[0], wall.color)
            a, b = np.array(wall.a), np.array(wall.b)
            v = (b - a) / wall.length_m
            yaw = math.degrees(math.atan2(v[0], v[1])) - 90.0  # the box's local x runs along the wall
            for s0, s1, y0, y1 in _wall_boxes(wall.length_m, wall.height_m, wall.holes):
                mid = a + v * (s0 + s1) / 2
                box((mid[0], (y0 + y1) / 2, mid[1]), (s1 - s0, y1 - y0, thickness), yaw, rgb, 0)
        library = meshes.library(config.render.mesh_cache_dir) if config.render.meshes else None
        for obj in self.house.objects:
            placement = library.placement(obj.object_type, obj.size,
                                          meshes.instance_key(digest, obj.instance_id, "model")) if library else None
            if placement is None:
                box(obj.position, obj.size, obj.yaw_deg, appearance.box_color(digest, obj.instance_id), obj.instance_id)
                continue
            # One visual per material part, all in the object's link: the mask keeps its instance id.
            parts = placement.mesh.parts
            classes = [meshes.material_class(obj.object_type, p.material) for p in parts]
            colors = appearance.part_colors(digest, obj.instance_id, classes)
            shape = c.createVisualShapeArray(
                shapeTypes=[pybullet.GEOM_MESH] * len(parts), fileNames=library.fitted_files(placement),
                rgbaColors=[[*rgb, 1.0] for rgb in colors])
            shapes.append((shape, _to_bullet(*obj.position), _yaw_quaternion(obj.yaw_deg)))
            instance_of_link.append(obj.instance_id)
            self.mesh_count += 1

        # The mask packs (link index + 1) into the top 8 bits of a 32-bit value: a body holds at
        # most LINKS_PER_BODY links, so a big house is several bodies, each with its lookup row.
        lookup = np.zeros((0, 256), dtype=np.uint16)
        for first in range(0, len(shapes), LINKS_PER_BODY):
            chunk = shapes[first:first + LINKS_PER_BODY]
            n = len(chunk)
            body = c.createMultiBody(
                baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=-1,
                basePosition=[0, 0, 0], baseOrientation=[0, 0, 0, 1],
                linkMasses=[0] * n, linkCollisionShapeIndices=[-1] * n,
                linkVisualShapeIndices=[s for s, _, _ in chunk],
                linkPositions=[p for _, p, _ in chunk], linkOrientations=[q for _, _, q in chunk],
                linkInertialFramePositions=[[0, 0, 0]] * n, linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
                linkParentIndices=[0] * n, linkJointTypes=[pybullet.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n,
            )
            if body >= len(lookup):
                lookup = np.concatenate([lookup, np.zeros((body + 1 - len(lookup), 256), dtype=np.uint16)])
            lookup[body, 1:n + 1] = instance_of_link[first:first + n]
        return lookup

    def camera(self, x: float, z: float, heading_deg: float) -> tuple[np.ndarray, list[float]]:
        """The camera's pose in the world (4x4, our frame) and pybullet's view matrix for it."""
        render = self.render_config
        transform = camera_to_world((x, render.camera_height_m, z), heading_deg, render.pitch_deg)
        eye = _to_bullet(*transform[:3, 3])
        forward = _to_bullet(*transform[:3, 2])
        up = _to_bullet(*(-transform[:3, 1]))
        return transform, self.client.computeViewMatrix(eye, [e + f for e, f in zip(eye, forward)], up)

    def render(self, x: float, z: float, heading_deg: float) -> Frame:
        render = self.render_config
        transform, view = self.camera(x, z, heading_deg)
        if self.renderer == "egl" and getattr(_EGL_CURRENT, "world", lambda: None)() is not self:
            raise RuntimeError("this World is closed, or its EGL context is not current on this thread (another "
                               "EGL World was loaded or closed here since): one EGL World per thread")
        with native_output_logged("EGL plugin"):
            _, _, rgba, depth_buffer, segmentation = self.client.getCameraImage(
                render.width, render.height, view, self._projection,
                renderer=pybullet.ER_BULLET_HARDWARE_OPENGL if self.renderer == "egl" else pybullet.ER_TINY_RENDERER,
                flags=pybullet.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, shadow=0,
                lightDirection=self.lighting.direction,
            )
        shape = (render.height, render.width)
        rgb = appearance.apply_gain(np.asarray(rgba, dtype=np.uint8).reshape(*shape, 4)[:, :, :3].copy(),
                                    self.lighting.gain)
        # The depth buffer is non-linear in [0, 1]; this inverts the projection to z along the
        # axis (float32 keeps it to ~0.03 mm at 5 m).
        buffer = np.asarray(depth_buffer, dtype=np.float32).reshape(shape)
        depth = np.float32(FAR_M * NEAR_M) / (np.float32(FAR_M) - np.float32(FAR_M - NEAR_M) * buffer)
        depth[(depth < render.depth_min_m) | (depth > render.depth_max_m)] = np.nan
        packed = np.asarray(segmentation, dtype=np.int32).reshape(shape).view(np.uint32)
        body, link = packed & 0xFF_FFFF, packed >> 24  # background is -1: body 0xFFFFFF, never ours
        foreign = body >= len(self._lookup)
        body[foreign] = 0
        instances = self._lookup[body, link]
        instances[foreign] = 0
        if render.rgb_noise_std > 0 or render.depth_noise > 0:
            rng = appearance.seeded(self.house.digest, "noise", f"{x:.4f}", f"{z:.4f}", f"{heading_deg:.3f}")
            rgb, depth = sensor.add_noise(rgb, depth, rng, render.rgb_noise_std, render.depth_noise,
                                          render.depth_min_m, render.depth_max_m)
        return Frame(rgb, depth, instances, transform)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.renderer == "egl":
            _EGL_CURRENT.world = lambda: None  # unloading an EGL plugin releases the thread's context
        try:
            with native_output_logged("EGL plugin"):
                self.client.disconnect()
        except pybullet.error:
            pass


def _wall_boxes(length: float, height: float, holes) -> list[tuple[float, float, float, float]]:
    """The solid parts of a wall rectangle [0, length] x [0, height] with rectangular holes,
    as (s0, s1, y0, y1) boxes: vertical slabs between hole edges, each minus its holes."""
    cuts = sorted({0.0, length, *(min(max(v, 0.0), length) for h in holes for v in (h.start_m, h.end_m))})
    boxes = []
    for s0, s1 in itertools.pairwise(cuts):
        if s1 - s0 < 1e-6:
            continue
        middle = (s0 + s1) / 2
        covering = [(h.bottom_m, h.top_m) for h in holes if h.start_m <= middle <= h.end_m]
        for y0, y1 in planar.subtract_intervals(0.0, height, covering):
            boxes.append((s0, s1, y0, y1))
    return boxes
