"""Regular grids in the ``world`` frame and vectorised bilinear/trilinear lookups with gradients.

Cell ``i`` along an axis has its centre at ``origin + (i + 0.5) * resolution``. Interpolation is
between cell centres; queries outside the grid are clamped to the border cells (gradient 0 there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray

__all__ = ["Grid", "bilinear", "trilinear"]


@dataclass(frozen=True)
class Grid:
    """An axis-aligned grid: ``origin`` (D,) m of the lower corner, ``resolution`` m, ``shape`` (D,)."""

    origin: tuple[float, ...]
    resolution: float
    shape: tuple[int, ...]

    def __post_init__(self) -> None:
        if self.resolution <= 0 or not np.isfinite(self.resolution):
            raise ValidationError(f"grid resolution must be > 0 m, but got {self.resolution}")
        if len(self.origin) != len(self.shape) or any(n < 1 for n in self.shape):
            raise ValidationError(f"grid origin {self.origin} and shape {self.shape} do not match")

    @classmethod
    def covering(cls, lower: ArrayLike, upper: ArrayLike, resolution: float) -> Grid:
        """The smallest grid with cells of ``resolution`` covering the box [lower, upper]."""
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        n = np.maximum(np.ceil((hi - lo) / resolution - 1e-9).astype(int), 1)
        return cls(tuple(float(v) for v in lo), float(resolution), tuple(int(v) for v in n))

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def upper(self) -> FloatArray:
        return np.asarray(self.origin) + np.asarray(self.shape) * self.resolution

    def centers(self, axis: int) -> FloatArray:
        """Cell-centre coordinates along ``axis`` (m)."""
        return self.origin[axis] + (np.arange(self.shape[axis]) + 0.5) * self.resolution

    def index(self, points: ArrayLike) -> NDArray[np.int64]:
        """(N, D) integer cell index of each point, clipped into the grid."""
        p = np.asarray(points, dtype=np.float64)[..., : self.ndim]
        idx = np.floor((p - np.asarray(self.origin)) / self.resolution).astype(np.int64)
        return np.clip(idx, 0, np.asarray(self.shape) - 1)

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        p = np.asarray(points, dtype=np.float64)[..., : self.ndim]
        return np.all((p >= np.asarray(self.origin)) & (p < self.upper), axis=-1)

    def center_of(self, index: ArrayLike) -> FloatArray:
        """World coordinates (N, D) of integer cell indices."""
        return np.asarray(self.origin) + (np.asarray(index, dtype=np.float64) + 0.5) * self.resolution


def _corner_weights(grid: Grid, points: FloatArray) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
    """Lower corner index (N, D), fractional offsets (N, D), and d(offset)/d(point) (N, D)."""
    u = (points - np.asarray(grid.origin)) / grid.resolution - 0.5
    hi = np.asarray(grid.shape, dtype=np.float64) - 1.0
    inside = (u >= 0.0) & (u <= hi)
    u = np.clip(u, 0.0, hi)
    i0 = np.minimum(np.floor(u).astype(np.int64), np.maximum(np.asarray(grid.shape) - 2, 0))
    frac = u - i0
    dfrac = np.where(inside, 1.0 / grid.resolution, 0.0)
    return i0, frac, dfrac


def bilinear(grid: Grid, values: FloatArray, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Value (N,) and gradient (N, 2) of a 2-D field at (N, ≥2) points (only x, y are used)."""
    p = np.asarray(points, dtype=np.float64)[:, :2]
    i0, f, df = _corner_weights(grid, p)
    i1 = np.minimum(i0 + 1, np.asarray(grid.shape) - 1)
    v00 = values[i0[:, 0], i0[:, 1]]
    v10 = values[i1[:, 0], i0[:, 1]]
    v01 = values[i0[:, 0], i1[:, 1]]
    v11 = values[i1[:, 0], i1[:, 1]]
    fx, fy = f[:, 0], f[:, 1]
    val = (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy
    gx = ((v10 - v00) * (1 - fy) + (v11 - v01) * fy) * df[:, 0]
    gy = ((v01 - v00) * (1 - fx) + (v11 - v10) * fx) * df[:, 1]
    return val, np.stack([gx, gy], axis=1)


def trilinear(grid: Grid, values: NDArray[np.floating], points: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Value (N,) and gradient (N, 3) of a 3-D field at (N, 3) points."""
    p = np.asarray(points, dtype=np.float64)
    i0, f, df = _corner_weights(grid, p)
    i1 = np.minimum(i0 + 1, np.asarray(grid.shape) - 1)
    x0, y0, z0 = i0.T
    x1, y1, z1 = i1.T
    c = [values[x, y, z].astype(np.float64) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    c000, c001, c010, c011, c100, c101, c110, c111 = c
    fx, fy, fz = f.T
    c00 = c000 * (1 - fx) + c100 * fx
    c01 = c001 * (1 - fx) + c101 * fx
    c10 = c010 * (1 - fx) + c110 * fx
    c11 = c011 * (1 - fx) + c111 * fx
    c0 = c00 * (1 - fy) + c10 * fy
    c1 = c01 * (1 - fy) + c11 * fy
    val = c0 * (1 - fz) + c1 * fz
    dz = (c1 - c0) * df[:, 2]
    dy = ((c10 - c00) * (1 - fz) + (c11 - c01) * fz) * df[:, 1]
    dx0 = (c100 - c000) * (1 - fy) + (c110 - c010) * fy
    dx1 = (c101 - c001) * (1 - fy) + (c111 - c011) * fy
    dx = (dx0 * (1 - fz) + dx1 * fz) * df[:, 0]
    return val, np.stack([dx, dy, dz], axis=1)
