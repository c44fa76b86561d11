"""The paper's depth errors (MADE, MARDE) and a z-buffered pinhole rendering of a cloud.

MADE  = 1/|Ω| Σ_Ω |D_pred − D_gt|            (metres)
MARDE = 1/|Ω| Σ_Ω |D_pred − D_gt| / D_gt · 100 (percent)

Ω is the set of common valid pixels: finite and within [min_depth, max_depth] (so > 0) in both
images. To evaluate a ``start``-frame cloud from the first camera:
``render_depth(start_to_cam(points), K)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray
from tadreamer.types import Intrinsics

__all__ = ["DepthErrors", "depth_errors", "render_depth"]


@dataclass(frozen=True)
class DepthErrors:
    """MADE (m) and MARDE (%) over ``valid_pixels`` common valid pixels (NaN when there are none)."""

    made_m: float
    marde_percent: float
    valid_pixels: int

    def to_dict(self) -> dict[str, float | int | None]:
        return {
            "made_m": None if math.isnan(self.made_m) else self.made_m,
            "marde_percent": None if math.isnan(self.marde_percent) else self.marde_percent,
            "valid_pixels": self.valid_pixels,
        }


def depth_errors(
    pred: ArrayLike, gt: ArrayLike, *, min_depth: float = 1e-6, max_depth: float = math.inf
) -> DepthErrors:
    """MADE and MARDE of a predicted depth image (H, W) against a ground-truth (ToF) one (H, W), m."""
    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if p.ndim != 2 or p.shape != g.shape:
        raise ValidationError(
            f"depth images must be two arrays of the same (H, W) shape, but got {p.shape} and {g.shape}"
        )
    if not (min_depth > 0 and max_depth > min_depth):
        raise ValidationError(f"need 0 < min_depth < max_depth, but got {min_depth} and {max_depth}")
    with np.errstate(invalid="ignore"):
        valid = (
            np.isfinite(p)
            & np.isfinite(g)
            & (p >= min_depth)
            & (g >= min_depth)
            & (p <= max_depth)
            & (g <= max_depth)
        )
    n = int(valid.sum())
    if n == 0:
        return DepthErrors(math.nan, math.nan, 0)
    err = np.abs(p[valid] - g[valid])
    return DepthErrors(float(err.mean()), float((err / g[valid]).mean() * 100.0), n)


def render_depth(points_cam: ArrayLike, intrinsics: Intrinsics) -> FloatArray:
    """Depth image (H, W) of OpenCV camera-frame points (N, 3): the nearest point per pixel wins.

    Pixel (r, c) has its centre at (u, v) = (c, r) (OpenCV): a point lands in
    c = round(fx·x/z + cx), r = round(fy·y/z + cy). The value is the point's z (m), 0 where no
    point lands. Points with z <= 0 or outside the image are ignored.
    """
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    h, w = intrinsics.height, intrinsics.width
    depth = np.zeros(h * w)
    z = p[:, 2]
    front = np.isfinite(p).all(axis=1) & (z > 0)
    p, z = p[front], z[front]
    col = np.floor(intrinsics.fx * p[:, 0] / z + intrinsics.cx + 0.5)
    row = np.floor(intrinsics.fy * p[:, 1] / z + intrinsics.cy + 0.5)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    flat = (row[inside] * w + col[inside]).astype(np.int64)
    z = z[inside]
    order = np.argsort(z, kind="stable")
    cells, first = np.unique(flat[order], return_index=True)
    depth[cells] = z[order][first]
    return depth.reshape(h, w)
