"""What the sensor saw: free space along its rays, and surfaces it saw from below.

A measured point is the end of a ray from the sensor's origin (its *viewpoint*). The voxels the
ray crossed before it reached the surface were observed empty (:func:`carve_free`); every other
voxel that holds no point is *unobserved*. A near-horizontal surface whose viewpoint lies below
its plane was seen from below (:func:`seen_from_below`): a ceiling, a canopy, a table top. Such a
surface is an overhead obstacle, never ground, and the space above it is hidden behind it: the
map treats that space as occupied unless some ray observed it empty (see
:func:`overhead_shadow`), so no flight climbs above a ceiling through space nobody saw and no
landing comes down on its top side.

Without viewpoints nothing is known to be free: the planner then reports every flight as
running through unobserved space, and surfaces seen from below cannot be told from roofs seen
from above.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray
from tadreamer.planning.grid import Grid

__all__ = ["OVERHEAD_TILT_DEG", "carve_free", "overhead_shadow", "point_origins", "seen_from_below"]

#: Steepest tilt (deg) of a surface that counts as overhead when its viewpoint is below it.
OVERHEAD_TILT_DEG = 30.0
#: Neighbours (voxel means) of the local plane fit behind a point's normal.
_NORMAL_NEIGHBOURS = 10
#: Largest surface variation λ₀/(λ₀+λ₁+λ₂) of a neighbourhood that still counts as a plane.
_MAX_VARIATION = 0.05
#: Ray samples per chunk of the vectorised carve (memory bound).
_CHUNK = 2_000_000


def point_origins(
    n_points: int, viewpoints: FloatArray, index: NDArray[np.integer] | None
) -> NDArray[np.int64]:
    """Which viewpoint (N,) measured each point: all the only one, or ``index`` for several.

    ``viewpoints`` (K, 3) m; ``index`` (N,) integers in [0, K) (needed when K > 1).
    """
    vp = np.asarray(viewpoints, dtype=np.float64).reshape(-1, 3)
    if len(vp) == 0:
        raise ValidationError("viewpoints must hold at least one sensor origin (x, y, z)")
    if not np.all(np.isfinite(vp)):
        raise ValidationError("viewpoints must be finite")
    if index is None:
        if len(vp) > 1:
            raise ValidationError(
                f"{len(vp)} viewpoints but the cloud has no 'viewpoint' attribute saying which "
                "point each one measured"
            )
        return np.zeros(n_points, dtype=np.int64)
    idx = np.asarray(index)
    if (
        idx.shape != (n_points,)
        or idx.dtype.kind not in "iu"
        or (len(idx) and (idx.min() < 0 or idx.max() >= len(vp)))
    ):
        raise ValidationError(
            f"the cloud's 'viewpoint' attribute must hold one integer in [0, {len(vp)}) per point"
        )
    return idx.astype(np.int64)


def carve_free(
    grid: Grid, points: FloatArray, viewpoints: FloatArray, origin: NDArray[np.int64], stop_short: float
) -> NDArray[np.bool_]:
    """Voxels (nx, ny, nz) that a ray from ``viewpoints[origin]`` to ``points`` (N, 3) crossed.

    Each ray is sampled every voxel up to ``stop_short`` m before its end (the surface and the
    noise about it are not free; a ray may skip the corner of a voxel, which then stays
    unobserved). Rays are deduplicated per viewpoint and block of 2 × 2 × 2 end voxels (nearly
    parallel rays cross the same voxels), so the work grows with the surface area seen, not
    with the point count.
    """
    free = np.zeros(grid.shape, dtype=bool)
    if len(points) == 0:
        return free
    res = grid.resolution
    shape = np.asarray(grid.shape)
    end_idx = grid.index(points) // 2
    flat_end = np.ravel_multi_index(tuple(end_idx.T), tuple((shape + 1) // 2))
    key = origin * int(np.prod((shape + 1) // 2)) + flat_end
    _, first = np.unique(key, return_index=True)
    o, p = viewpoints[origin[first]], points[first]
    d = p - o
    length = np.linalg.norm(d, axis=1)
    step = res
    n = np.maximum(np.floor((length - stop_short) / step).astype(np.int64) + 1, 0)
    keep = n > 0
    o, d, length, n = o[keep], d[keep], length[keep], n[keep]
    unit = d / np.maximum(length, 1e-12)[:, None]
    # per axis, contiguous: the same elementwise arithmetic as on (N, 3) rows, fewer temporaries
    o_ax = [np.ascontiguousarray(o[:, a]) for a in range(3)]
    u_ax = [np.ascontiguousarray(unit[:, a]) for a in range(3)]
    flat_free = free.reshape(-1)
    bounds = np.concatenate([[0], np.cumsum(n)])
    start = 0
    while start < len(n):
        stop = int(np.searchsorted(bounds, bounds[start] + _CHUNK, side="right")) - 1
        stop = max(stop, start + 1)
        counts = n[start:stop]
        ray = np.repeat(np.arange(start, stop), counts)
        along = (np.arange(int(counts.sum())) - np.repeat(bounds[start:stop] - bounds[start], counts)) * step
        flat = np.zeros(len(ray), dtype=np.int64)
        inside = np.ones(len(ray), dtype=bool)
        for a in range(3):
            q = o_ax[a][ray] + u_ax[a][ray] * along
            q -= grid.origin[a]
            q /= res
            i = np.floor(q).astype(np.int64)
            inside &= (i >= 0) & (i < shape[a])
            flat *= int(shape[a])
            flat += i
        flat_free[flat[inside]] = True
        start = stop
    return free


def _voxel_means(points: FloatArray, resolution: float) -> tuple[NDArray[np.int64], FloatArray]:
    """Per point its voxel (N,) and per voxel the mean of its points (M, 3)."""
    vox = np.floor((points - points.min(axis=0)) / resolution).astype(np.int64)
    n = vox.max(axis=0) + 1
    key = (vox[:, 0] * n[1] + vox[:, 1]) * n[2] + vox[:, 2]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    # bincount sums each voxel's points in input order, as np.add.at did (the same sums), faster
    sums = [np.bincount(inverse, weights=points[:, a], minlength=len(counts)) for a in range(3)]
    return inverse, np.column_stack(sums) / counts[:, None]


def seen_from_below(
    points: FloatArray,
    origins: FloatArray,
    resolution: float,
    *,
    max_tilt_deg: float = OVERHEAD_TILT_DEG,
    steep_deg: float = 90.0,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Points (N,) on a near-horizontal surface whose viewpoint lies below its plane (overhead),
    and points that cannot be ground though nothing hides above them (not ground).

    Only points above their viewpoint qualify: ground higher than the sensor is seen from above
    its plane (an uphill slope facing the sensor), so such a point is *not ground* when its
    surface is steeper than ``steep_deg`` (a wall seen above the sensor, whose lowest visible
    band would otherwise be the lowest point of its column) or its viewpoint is not above its
    plane. It is *overhead* when, in addition, the surface is tilted at most ``max_tilt_deg``
    and the viewpoint lies at least two voxels and 5° below the plane (a ceiling, a canopy, a
    table top). Normals come from a least-squares plane through the ``_NORMAL_NEIGHBOURS``
    nearest voxel means (voxels of ``resolution``) within three voxels; a point too sparse
    for a plane, or on an edge or corner (surface variation above ``_MAX_VARIATION``), is not
    ground (nothing shows it was seen from above), but not overhead either.
    """
    out = np.zeros(len(points), dtype=bool)
    steep = np.zeros(len(points), dtype=bool)
    cand = points[:, 2] > origins[:, 2] + resolution
    if not cand.any():
        return out, steep
    inverse, means = _voxel_means(points, resolution)
    normals = np.full((len(means), 3), np.nan)  # upward unit normal per voxel, NaN = none
    need = np.flatnonzero(np.bincount(inverse[cand], minlength=len(means)))  # np.unique, without its sort
    tree = cKDTree(means)
    k = min(_NORMAL_NEIGHBOURS, len(means))
    dist, nbr = tree.query(means[need], k=k, distance_upper_bound=3.0 * resolution)
    dist, nbr = dist.reshape(len(need), k), nbr.reshape(len(need), k)
    valid = np.isfinite(dist)
    ok = valid.sum(axis=1) >= 4
    nb = np.where(valid[..., None], means[np.minimum(nbr, len(means) - 1)], 0.0)
    w = valid.astype(np.float64)
    cnt = np.maximum(w.sum(axis=1), 1.0)
    mu = (nb * w[..., None]).sum(axis=1) / cnt[:, None]
    c = (nb - mu[:, None, :]) * w[..., None]
    cov = np.einsum("mki,mkj->mij", c, c) / cnt[:, None, None]
    vals, vecs = np.linalg.eigh(cov)
    nrm = vecs[:, :, 0]
    nrm *= np.where(nrm[:, 2:3] < 0, -1.0, 1.0)
    # an edge or corner (wall meets ceiling) is no plane: its "normal" is a compromise
    variation = vals[:, 0] / np.maximum(vals.sum(axis=1), 1e-18)
    normals[need] = np.where((ok & (variation <= _MAX_VARIATION))[:, None], nrm, np.nan)
    n = normals[inverse[cand]]
    flat = n[:, 2] >= math.cos(math.radians(max_tilt_deg))
    v = origins[cand] - points[cand]
    along = np.einsum("ij,ij->i", v, np.nan_to_num(n))
    below = along < -np.maximum(2.0 * resolution, math.sin(math.radians(5.0)) * np.linalg.norm(v, axis=1))
    known = np.isfinite(n[:, 2])
    out[np.flatnonzero(cand)] = known & flat & below
    too_steep = np.nan_to_num(n[:, 2], nan=1.0) < math.cos(math.radians(steep_deg))
    steep[np.flatnonzero(cand)] = ~known | too_steep | (along <= 0.0)
    return out, steep


def overhead_shadow(
    grid: Grid, below_points: FloatArray, seen_free: NDArray[np.bool_] | None
) -> NDArray[np.bool_]:
    """Voxels (nx, ny, nz) above a surface seen from below in its column that no ray observed
    empty: hidden behind the surface, so treated as occupied. Each column's shadow starts at the
    lowest such point in it or its 8 neighbours (so the gaps between a far surface's samples
    are closed, at the cost of one cell around it)."""
    shadow = np.zeros(grid.shape, dtype=bool)
    if len(below_points) == 0:
        return shadow
    idx = grid.index(below_points)
    nx, ny, nz = grid.shape
    low = np.full(nx * ny, nz, dtype=np.int64)
    np.minimum.at(low, idx[:, 0] * ny + idx[:, 1], idx[:, 2])
    low = ndimage.minimum_filter(low.reshape(nx, ny), size=3, mode="nearest").reshape(-1)
    cols = np.flatnonzero(low < nz)
    cx, cy = np.divmod(cols, ny)
    k = np.arange(nz)
    above = k[None, :] > low[cols][:, None]
    if seen_free is not None:
        above &= ~seen_free[cx, cy]
    shadow[cx, cy] = above
    return shadow
