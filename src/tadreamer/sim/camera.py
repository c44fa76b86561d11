"""Pinhole camera geometry for the simulator: configs, poses and per-pixel rays.

Pixel convention (OpenCV): pixel (row v, column u) is the sample at image coordinates (u, v), so
a point projects to the pixel ``round(fx·x/z + cx), round(fy·y/z + cy)``. Rays are returned with
unit camera-z component, so the ray parameter ``t`` of a hit *is* its depth (z in the camera).

Camera mounting: the robot's camera looks along the body's +x axis, level (no pitch or roll);
its optical centre is the body reference point. ``T_world_cam = T_world_body · M`` with
``M = M_START_CAM`` (FLU body axes ← OpenCV camera axes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from tadreamer.errors import ValidationError
from tadreamer.frames import M_START_CAM, FloatArray, make_transform, rotation_from_yaw
from tadreamer.types import Intrinsics

__all__ = ["CameraConfig", "body_pose", "camera_pose", "pixel_rays"]


@dataclass(frozen=True)
class CameraConfig:
    """The robot's RGB camera: image size (px) and horizontal field of view (degrees).

    Square pixels, principal point at the image centre. 320×240 at 80° is the simulator's
    default: small enough to render a frame in a fraction of a second.
    """

    width: int = 320
    height: int = 240
    hfov_deg: float = 80.0

    def __post_init__(self) -> None:
        if self.width < 2 or self.height < 2:
            raise ValidationError(f"camera image must be at least 2×2 px, got {self.width}×{self.height}")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ValidationError(f"camera hfov must be in [1°, 170°], got {self.hfov_deg}°")

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_fov(math.radians(self.hfov_deg), self.width, self.height)


def body_pose(position: ArrayLike, yaw: float) -> FloatArray:
    """T_world_body (4×4) of a level body at ``position`` heading ``yaw`` (rad)."""
    return make_transform(rotation_from_yaw(float(yaw)), np.asarray(position, dtype=float))


def camera_pose(T_world_body: ArrayLike) -> FloatArray:
    """T_world_cam of the level forward camera whose optical centre is the body origin."""
    T = np.array(T_world_body, dtype=np.float64)
    T[:3, :3] = T[:3, :3] @ M_START_CAM
    return T


def pixel_rays(
    intrinsics: Intrinsics, T_world_cam: ArrayLike, stride: int = 1
) -> tuple[FloatArray, FloatArray]:
    """Origins and directions (H·W, 3) in ``world`` for every ``stride``-th pixel, row-major.

    Directions are ``R · K⁻¹ [u, v, 1]``: not unit length, camera-z component 1, so a hit's ray
    parameter equals its depth.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    u = np.arange(0, intrinsics.width, stride, dtype=np.float64)
    v = np.arange(0, intrinsics.height, stride, dtype=np.float64)
    uu, vv = np.meshgrid(u, v)
    d_cam = np.stack(
        [(uu - intrinsics.cx) / intrinsics.fx, (vv - intrinsics.cy) / intrinsics.fy, np.ones_like(uu)],
        axis=-1,
    ).reshape(-1, 3)
    dirs = d_cam @ T[:3, :3].T
    origins = np.broadcast_to(T[:3, 3], dirs.shape).copy()
    return origins, dirs
