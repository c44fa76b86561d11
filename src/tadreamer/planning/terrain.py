"""2.5-D terrain from a measured cloud (``world`` frame, z up): ground vs obstacles, heights, normals.

Ground is found with a progressive morphological filter (Zhang et al. 2003, IEEE TGRS 41(4)) on the
per-cell lowest point: an opening with growing windows removes objects narrower than the window,
and cells that drop by more than ``dh_k = max_step + tan(max_slope) · (w_k − w_{k−1}) · res`` at
step k are not ground. The floor therefore stays ground and is never an obstacle. A point is an
obstacle when it stands more than ``ground.max_step`` above that surface.

Heights are the mean of the ground points per cell; cells without ground points (under
obstacles, outside the scan) take the nearest ground cell's height, then the map is smoothed
with σ = 1 cell. Slope uses the footprint-smoothed surface (what the chassis feels); roughness is
the RMS residual against it over the footprint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from tadreamer.frames import FloatArray
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.grid import Grid, bilinear

__all__ = ["TerrainMap", "build_terrain", "classify_ground"]

#: Largest obstacle footprint (m) the morphological filter removes from the ground surface.
MAX_OBSTACLE_WIDTH_M = 6.0


@dataclass(frozen=True, eq=False)
class TerrainMap:
    """A height field over a 2-D ``grid`` (nx, ny) in ``world``.

    ``height`` m (terrain surface, no ride height); ``normal`` (nx, ny, 3) unit up-normals;
    ``slope`` rad; ``roughness`` m; ``observed`` cells with ground points; ``known`` cells within
    one footprint of an observed cell; ``traversable_terrain`` slope and roughness within limits
    and inside the scan's x-y extent, since the robot never rolls off the measured map (holes
    inside it are allowed, at a cost; obstacles are handled by the band field, see
    :mod:`tadreamer.planning.esdf`);
    ``cost`` in [0, 1] (slope, roughness, unknown), the 2-D search's terrain cost.
    """

    grid: Grid
    height: FloatArray
    normal: FloatArray
    slope: FloatArray
    roughness: FloatArray
    observed: NDArray[np.bool_]
    known: NDArray[np.bool_]
    traversable_terrain: NDArray[np.bool_]
    cost: FloatArray

    def height_at(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Terrain height (N,) and its gradient (N, 2) at (N, ≥2) points (bilinear)."""
        return bilinear(self.grid, self.height, points)

    def cell_values(self, field: NDArray, points: FloatArray) -> NDArray:
        """Nearest-cell lookup of a per-cell array at (N, ≥2) points."""
        idx = self.grid.index(points)
        return field[idx[:, 0], idx[:, 1]]


def _cell_lowest(grid: Grid, points: FloatArray) -> tuple[FloatArray, NDArray[np.int64]]:
    """Lowest z per cell (inf where empty) and the flat cell index of each point."""
    idx = grid.index(points)
    flat = idx[:, 0] * grid.shape[1] + idx[:, 1]
    zmin = np.full(grid.shape[0] * grid.shape[1], np.inf)
    np.minimum.at(zmin, flat, points[:, 2])
    return zmin.reshape(grid.shape), flat


def _nearest_fill(values: FloatArray, valid: NDArray[np.bool_]) -> FloatArray:
    if valid.all():
        return values.copy()
    idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return values[tuple(idx)]


def _morphological_ground(
    lowest: FloatArray, observed: NDArray[np.bool_], res: float, robot: RobotConfig
) -> NDArray[np.bool_]:
    """True for cells whose lowest point is ground (progressive morphological filter + step test).

    The slope-scaled threshold keeps hills but also keeps wide, low, flat-topped objects (a
    2 m × 2 m box 0.3 m tall). Those are bounded by a near-vertical step, which a hill is not:
    a raised connected region (above the final opened surface by more than ``max_step``) that
    contains a cell more than ``2·max_step`` above a 4-neighbour is an object, not terrain.
    """
    surface = _nearest_fill(lowest, observed)
    tan_slope = math.tan(math.radians(robot.ground.max_slope_deg))
    dh0 = robot.ground.max_step
    max_w = max(3, int(MAX_OBSTACLE_WIDTH_M / res) | 1)
    windows = [3]
    while windows[-1] < max_w:
        windows.append(min(2 * windows[-1] - 1, max_w))
    ground = observed.copy()
    current, prev_w = surface, 1
    for w in windows:
        opened = ndimage.maximum_filter(
            ndimage.minimum_filter(current, size=w, mode="nearest"), size=w, mode="nearest"
        )
        dh = dh0 + tan_slope * (w - prev_w) * res
        ground &= current - opened <= dh
        current, prev_w = opened, w
    raised = surface - current > dh0
    step = np.zeros_like(raised)
    for axis in (0, 1):
        d = np.diff(surface, axis=axis)
        lo_sl = [slice(None)] * 2
        hi_sl = [slice(None)] * 2
        lo_sl[axis], hi_sl[axis] = slice(None, -1), slice(1, None)
        step[tuple(lo_sl)] |= -d > 2 * dh0
        step[tuple(hi_sl)] |= d > 2 * dh0
    labels, n = ndimage.label(raised, structure=np.ones((3, 3), dtype=bool))
    if n:
        stepped = np.bincount(labels[step & raised], minlength=n + 1) > 0
        stepped[0] = False
        ground &= ~stepped[labels]
    return ground


def classify_ground(
    points: FloatArray, grid: Grid, robot: RobotConfig
) -> tuple[NDArray[np.bool_], FloatArray, NDArray[np.int64]]:
    """Ground mask (N,) for the points, the reference surface per cell, and each point's flat cell."""
    lowest, flat = _cell_lowest(grid, points)
    observed = np.isfinite(lowest)
    ground_cells = _morphological_ground(lowest, observed, grid.resolution, robot)
    reference = _nearest_fill(lowest, ground_cells if ground_cells.any() else observed)
    above = points[:, 2] - reference.reshape(-1)[flat]
    return above <= robot.ground.max_step, reference, flat


def build_terrain(points: FloatArray, grid: Grid, robot: RobotConfig) -> tuple[TerrainMap, NDArray[np.bool_]]:
    """Terrain map over ``grid`` and the ground mask of ``points`` (N, 3) in ``world``."""
    res = grid.resolution
    is_ground, reference, flat = classify_ground(points, grid, robot)
    ncell = grid.shape[0] * grid.shape[1]
    gflat = flat[is_ground]
    count = np.bincount(gflat, minlength=ncell).reshape(grid.shape)
    total = np.bincount(gflat, weights=points[is_ground, 2], minlength=ncell).reshape(grid.shape)
    observed = count > 0
    raw = np.where(observed, total / np.maximum(count, 1), reference)
    height = ndimage.gaussian_filter(
        _nearest_fill(raw, observed) if observed.any() else raw, sigma=1.0, mode="nearest"
    )

    foot = max(1.0, robot.radius / res)
    smooth = ndimage.gaussian_filter(height, sigma=foot / 2.0, mode="nearest")
    gx, gy = np.gradient(smooth, res)
    normal = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    slope = np.arccos(np.clip(normal[..., 2], -1.0, 1.0))
    size = int(2 * math.ceil(foot) + 1)
    resid2 = np.where(observed, (raw - smooth) ** 2, 0.0)
    n_obs = ndimage.uniform_filter(observed.astype(np.float64), size=size, mode="constant")
    mean_resid2 = ndimage.uniform_filter(resid2, size=size, mode="constant") / np.maximum(n_obs, 1e-9)
    rough = np.sqrt(np.maximum(mean_resid2, 0.0))
    rough = np.where(n_obs > 0, rough, 0.0)
    known = (
        ndimage.distance_transform_edt(~observed) * res <= max(robot.radius, 2 * res)
        if observed.any()
        else observed
    )

    g = robot.ground
    max_slope = math.radians(g.max_slope_deg)
    cx, cy = grid.centers(0), grid.centers(1)
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    scanned = ((cx >= lo[0]) & (cx <= hi[0]))[:, None] & ((cy >= lo[1]) & (cy <= hi[1]))[None, :]
    traversable = (slope <= max_slope) & (rough <= g.max_roughness) & scanned
    cost = 0.5 * np.clip(slope / max_slope, 0, 1) + 0.5 * np.clip(rough / g.max_roughness, 0, 1)
    cost = np.clip(cost + np.where(known, 0.0, 0.5), 0.0, 1.0)
    terrain = TerrainMap(grid, height, normal, slope, rough, observed, known, traversable, cost)
    return terrain, is_ground
