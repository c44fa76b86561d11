"""Pinhole RGB renderer: ray casting, procedural texture, Lambert + ambient shading, sky, haze.

One call renders one view and returns everything the simulator knows about it (depth, semantic
labels, primitive ids, hit points), so sensors and tests read ground truth from the same rays
the image was made from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tadreamer.frames import FloatArray
from tadreamer.sim.camera import pixel_rays
from tadreamer.sim.raycast import RayHits
from tadreamer.sim.scene import Label, Lighting, Scene
from tadreamer.sim.texture import get_texture
from tadreamer.types import Intrinsics

__all__ = ["RenderedView", "render", "render_rays", "shade"]

#: Default far limit (m) of the RGB camera; beyond it a ray shows sky (or haze indoors).
DEFAULT_FAR = 80.0


@dataclass(frozen=True, eq=False)
class RenderedView:
    """One rendered view (H×W).

    ``rgb`` uint8; ``depth`` float64 camera-z in metres (0 where no surface within range);
    ``label`` int32 :class:`Label` values; ``instance`` int32 scene primitive index (−1 = none);
    ``points`` (H, W, 3) world hit points (NaN where none); ``normal`` (H, W, 3) world unit normals.
    """

    rgb: NDArray[np.uint8]
    depth: FloatArray
    label: NDArray[np.int32]
    instance: NDArray[np.int32]
    points: FloatArray
    normal: FloatArray
    intrinsics: Intrinsics
    T_world_cam: FloatArray

    @property
    def valid(self) -> NDArray[np.bool_]:
        return self.depth > 0


def shade(
    scene: Scene, hits: RayHits, origins: FloatArray, dirs: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Linear-RGB colour (N, 3) and world hit points (N, 3; NaN on misses) of cast rays."""
    n = len(dirs)
    light: Lighting = scene.lighting
    unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    elevation = np.clip(unit[:, 2], 0.0, 1.0) ** 0.5
    horizon = np.asarray(light.sky_horizon)
    colour = horizon + elevation[:, None] * (np.asarray(light.sky_zenith) - horizon)
    points = hits.points(origins, dirs)
    hit = hits.hit
    if not np.any(hit):
        return colour, points
    normals = hits.normal.copy()
    facing_away = np.einsum("ij,ij->i", normals, unit) > 0
    normals[facing_away] *= -1.0  # shade the side the ray sees
    sun = np.asarray(light.sun_direction, dtype=float)
    sun /= np.linalg.norm(sun)
    lambert = np.clip(normals @ sun, 0.0, None)
    sky_fill = 0.75 + 0.25 * normals[:, 2]  # ceilings still catch bounced light
    intensity = light.ambient * sky_fill + light.sun * lambert
    albedo = np.zeros((n, 3))
    for k, prim in enumerate(scene.primitives):
        rows = np.nonzero(hits.index == k)[0]
        if len(rows):
            texture = get_texture(prim.texture)
            albedo[rows] = texture(points[rows], normals[rows], np.asarray(prim.color, dtype=float))
    lit = albedo * intensity[:, None]
    if light.fog_distance > 0:
        dist = hits.t * np.linalg.norm(dirs, axis=1)
        haze = 1.0 - np.exp(-np.where(hit, dist, 0.0) / light.fog_distance)
        lit = lit + haze[:, None] * (horizon - lit)
    colour[hit] = lit[hit]
    return colour, points


def to_uint8(linear_rgb: FloatArray) -> NDArray[np.uint8]:
    """Linear RGB in [0, 1] to 8-bit sRGB-ish (gamma 2.2)."""
    return np.round(255.0 * np.clip(linear_rgb, 0.0, 1.0) ** (1.0 / 2.2)).astype(np.uint8)


def render_rays(
    scene: Scene,
    origins: FloatArray,
    dirs: FloatArray,
    shape: tuple[int, int],
    intrinsics: Intrinsics,
    T_world_cam: ArrayLike,
    t_max: float = DEFAULT_FAR,
) -> RenderedView:
    """Render pre-built rays (row-major, ``shape = (H, W)``); ``dirs`` must have camera-z = 1 in
    the camera whose depth is reported (see :func:`tadreamer.sim.camera.pixel_rays`)."""
    h, w = shape
    hits = scene.cast(origins, dirs, t_max)
    colour, points = shade(scene, hits, origins, dirs)
    depth = np.where(hits.hit, hits.t, 0.0)
    labels = np.where(hits.hit, scene.labels[np.maximum(hits.index, 0)], int(Label.NONE))
    normal = np.where(hits.hit[:, None], hits.normal, 0.0)
    return RenderedView(
        rgb=to_uint8(colour).reshape(h, w, 3),
        depth=depth.reshape(h, w),
        label=labels.astype(np.int32).reshape(h, w),
        instance=hits.index.astype(np.int32).reshape(h, w),
        points=points.reshape(h, w, 3),
        normal=normal.reshape(h, w, 3),
        intrinsics=intrinsics,
        T_world_cam=np.asarray(T_world_cam, dtype=np.float64),
    )


def render(
    scene: Scene, intrinsics: Intrinsics, T_world_cam: ArrayLike, t_max: float = DEFAULT_FAR
) -> RenderedView:
    """Render the view of a pinhole camera at ``T_world_cam`` (OpenCV axes)."""
    origins, dirs = pixel_rays(intrinsics, T_world_cam)
    return render_rays(
        scene, origins, dirs, (intrinsics.height, intrinsics.width), intrinsics, T_world_cam, t_max
    )
