"""2.5-D terrain from a measured cloud (``world`` frame, z up): ground vs obstacles, heights, normals.

**Ground filter.** A progressive morphological filter (Zhang et al. 2003, IEEE TGRS 41(4)) on
the per-cell lowest point: openings with growing windows (up to ``terrain.max_object_width``)
remove objects narrower than the window, and a cell whose lowest point drops by more than
``dh_k = dh0 + tan(filter_slope) · (w_k − w_{k−1}) · res`` at step k is not ground, with
``dh0 = max_step + 2·noise``. Wide flat-topped objects survive that test (a 2 m box, a roof), so
a raised region (above the final opening by more than ``dh0``) that holds a near-vertical step
(more than ``2·dh0`` and steeper than 70° between 4-neighbours) is an object, not a hill. The
filter's slope is the terrain's, not the robot's: a steep bank is ground the robot cannot climb,
not an obstacle. A point is ground when it lies within ``dh0`` of the local plane through the
ground cells' lowest points, evaluated at the point's own x, y (so slopes inside a coarse cell
do not turn ground into obstacles). The floor is therefore never an obstacle.

**Surface.** Heights, slopes and roughness come from local least-squares planes through the
ground points (first-order, Gaussian-weighted moving least squares): per cell, the plane fitted
to the ground points with weights ``exp(−d²/2σ²)`` gives the height at the cell centre, the
slope (its gradient) and the roughness (the RMS residual of the points about the plane, not
their raw spread, so a smooth slope is not rough). The finest σ is half the footprint
(``terrain.fit_radius``, default the robot radius). Where too few points support it (sparse
data, holes under obstacles, sensor shadows) σ doubles, up to ``terrain.max_gap``: holes are
filled by interpolation from their rims with a ``confidence`` = σ_finest / σ_used. A cell
without ground points is filled only when the weighted centroid of its support lies within
σ/2 of it (interpolation, never extrapolation past the scan's edge); cells that no scale
fills are unknown and not traversable. The moments are summed once per cell and aggregated
over a pyramid of coarser cells, so every scale costs a few Gaussian filters.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from tadreamer.frames import FloatArray
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.grid import Grid, bilinear

__all__ = [
    "SOURCE_IMAGINED",
    "SOURCE_MEASURED",
    "SOURCE_NONE",
    "LocalPlanes",
    "TerrainMap",
    "build_terrain",
    "classify_ground",
    "fit_local_planes",
]

#: Steepest step (deg) between neighbouring cells that still counts as sloping terrain.
STEP_ANGLE_DEG = 70.0
#: A raised region whose rim is at least this fraction steps down is an object, not a hill.
RIM_STEP_FRACTION = 0.5


@dataclass(frozen=True, eq=False)
class TerrainMap:
    """A height field over a 2-D ``grid`` (nx, ny) in ``world``.

    ``height`` m (terrain surface, no ride height); ``normal`` (nx, ny, 3) unit up-normals;
    ``slope`` rad; ``roughness`` m (RMS residual about the local plane); ``observed`` cells
    holding ground points; ``known`` cells whose surface was measured or interpolated (see the
    module docstring); ``confidence`` in (0, 1] (1 = fitted at the finest scale, 0 = unknown);
    ``traversable_terrain`` slope and roughness within limits on known cells, so the robot never
    rolls off the measured map (obstacles are handled by the band field, see
    :mod:`tadreamer.planning.esdf`); ``cost`` in [0, 1] (slope, roughness, low confidence),
    the 2-D search's terrain cost; ``source`` per cell :data:`SOURCE_MEASURED`,
    :data:`SOURCE_IMAGINED` (known only from the imagined cloud) or :data:`SOURCE_NONE`.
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
    confidence: FloatArray
    source: NDArray[np.uint8] | None = None

    def height_at(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Terrain height (N,) and its gradient (N, 2) at (N, ≥2) points (bilinear)."""
        return bilinear(self.grid, self.height, points)

    def cell_values(self, field: NDArray, points: FloatArray) -> NDArray:
        """Nearest-cell lookup of a per-cell array at (N, ≥2) points."""
        idx = self.grid.index(points)
        return field[idx[:, 0], idx[:, 1]]


@dataclass(frozen=True, eq=False)
class LocalPlanes:
    """A local plane per cell of ``grid``: ``height`` at the cell centre (m), ``gradient``
    (nx, ny, 2), ``level`` (0 = finest σ, k = σ·2^k, −1 = no fit) and ``sigma`` (m) of the
    finest scale."""

    grid: Grid
    height: FloatArray
    gradient: FloatArray
    level: NDArray[np.int64]
    sigma: float

    @property
    def fitted(self) -> NDArray[np.bool_]:
        return self.level >= 0

    def at_points(self, points: FloatArray) -> FloatArray:
        """Height (N,) of each point's own cell plane at the point's x, y (NaN where no fit)."""
        idx = self.grid.index(points)
        c = self.grid.center_of(idx)
        i, j = idx[:, 0], idx[:, 1]
        g = self.gradient[i, j]
        h = self.height[i, j] + g[:, 0] * (points[:, 0] - c[:, 0]) + g[:, 1] * (points[:, 1] - c[:, 1])
        return np.where(self.level[i, j] >= 0, h, np.nan)


def _cell_lowest(grid: Grid, points: FloatArray) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.int64]]:
    """Lowest z per cell (inf where empty), the index of that point (−1), each point's flat cell."""
    idx = grid.index(points)
    flat = idx[:, 0] * grid.shape[1] + idx[:, 1]
    zmin = np.full(grid.shape[0] * grid.shape[1], np.inf)
    np.minimum.at(zmin, flat, points[:, 2])
    at_min = np.flatnonzero(points[:, 2] == zmin[flat])
    lowest_idx = np.full(grid.shape[0] * grid.shape[1], -1, dtype=np.int64)
    lowest_idx[flat[at_min[::-1]]] = at_min[::-1]  # ties: one of the lowest points
    return zmin.reshape(grid.shape), lowest_idx.reshape(grid.shape), flat


def _nearest_fill(values: FloatArray, valid: NDArray[np.bool_]) -> FloatArray:
    if valid.all() or not valid.any():
        return values.copy()
    idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return values[tuple(idx)]


def _ground_tolerance(robot: RobotConfig) -> float:
    """dh0 (m): how far above the ground surface a point may lie and still be ground."""
    return robot.ground.max_step + 2.0 * robot.planner.terrain.noise


def _morphological_ground(
    lowest: FloatArray,
    observed: NDArray[np.bool_],
    lowest_xy: FloatArray,
    res: float,
    robot: RobotConfig,
) -> NDArray[np.bool_]:
    """True for cells whose lowest point is ground (progressive morphological filter + step test).

    ``lowest_xy`` (nx, ny, 2) is where each observed cell's lowest point lies. Empty cells take
    the nearest observed cell's lowest point; a step between 4-neighbours is measured between
    the points the two values come from, so gaps in sparse data do not look like cliffs.
    """
    opts = robot.planner.terrain
    if observed.all() or not observed.any():
        surface, src_xy = lowest.copy(), lowest_xy
    else:
        src = ndimage.distance_transform_edt(~observed, return_distances=False, return_indices=True)
        surface, src_xy = lowest[tuple(src)], lowest_xy[tuple(src)]
    tan_slope = math.tan(math.radians(min(opts.filter_slope_deg, 89.0)))
    dh0 = _ground_tolerance(robot)
    max_w = max(3, int(opts.max_object_width / res) | 1)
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
    return ground & ~_stepped_objects(raised, surface, src_xy, res, dh0, tan_slope, opts.noise)


def _stepped_objects(
    raised: NDArray[np.bool_],
    surface: FloatArray,
    src_xy: FloatArray,
    res: float,
    dh0: float,
    tan_slope: float,
    noise: float,
) -> NDArray[np.bool_]:
    """Cells of objects: smooth segments that rise above the terrain and end in steps down.

    The surface is split into segments of 4-neighbours no steeper than the filter's terrain
    slope between their source points (plus twice the height noise). Between segments, a step
    is a drop of more than ``2·dh0`` that is steeper than ``STEP_ANGLE_DEG`` over the run
    between the source points (less one cell, for where in its cell a point lies); other
    differences (the side of a box seen in one cell, a gap) are neither. A segment is an object
    when it holds a raised cell and at least ``RIM_STEP_FRACTION`` of its edges to other
    segments are steps down from it: a box, a roof, a canopy, but not a hill, a terrace reached
    by a ramp (the ramp joins it to the terrain), or a hillside with a house on it (the house
    is its own segment). The largest segment is the terrain, never an object.
    """
    nx, ny = raised.shape
    if not raised.any():
        return raised
    tan_step = math.tan(math.radians(STEP_ANGLE_DEG))
    flat = np.arange(nx * ny).reshape(nx, ny)
    pairs = []
    for axis in (0, 1):
        lo_sl = [slice(None)] * 2
        hi_sl = [slice(None)] * 2
        lo_sl[axis], hi_sl[axis] = slice(None, -1), slice(1, None)
        lo, hi = tuple(lo_sl), tuple(hi_sl)
        d = surface[hi] - surface[lo]
        dist = np.linalg.norm(src_xy[hi] - src_xy[lo], axis=-1)
        steep = (np.abs(d) > 2 * dh0) & (np.abs(d) > tan_step * np.maximum(dist - res, 0.0))
        level = np.abs(d) <= tan_slope * dist + 2 * noise
        pairs.append((flat[lo].ravel(), flat[hi].ravel(), d.ravel(), steep.ravel(), level.ravel()))
    a = np.concatenate([p[0] for p in pairs])
    b = np.concatenate([p[1] for p in pairs])
    d = np.concatenate([p[2] for p in pairs])
    steep = np.concatenate([p[3] for p in pairs])
    join = np.concatenate([p[4] for p in pairs]) & ~steep  # the rest neither joins nor is a step
    graph = coo_matrix((np.ones(int(join.sum())), (a[join], b[join])), shape=(nx * ny, nx * ny))
    n_seg, label = connected_components(graph, directed=False)
    cross = label[a] != label[b]
    ca, cb = label[a[cross]], label[b[cross]]
    n_edge = np.bincount(ca, minlength=n_seg) + np.bincount(cb, minlength=n_seg)
    dc, sc = d[cross], steep[cross]
    n_down = np.bincount(ca[sc & (dc < 0)], minlength=n_seg) + np.bincount(cb[sc & (dc > 0)], minlength=n_seg)
    has_raised = np.bincount(label[raised.reshape(-1)], minlength=n_seg) > 0
    size = np.bincount(label, minlength=n_seg)
    obj = has_raised & (n_edge > 0) & (n_down >= RIM_STEP_FRACTION * n_edge)
    obj[np.argmax(size)] = False
    return obj[label].reshape(nx, ny)


def _halve(values: FloatArray) -> FloatArray:
    """Sums over 2 × 2 blocks (zero-padded to even sizes): the next level of a moment pyramid."""
    nx, ny = values.shape
    v = np.pad(values, ((0, nx % 2), (0, ny % 2))) if (nx % 2 or ny % 2) else values
    return v[0::2, 0::2] + v[1::2, 0::2] + v[0::2, 1::2] + v[1::2, 1::2]


class _Scale:
    """One scale of the pyramid: ``level`` (0 = finest σ, k = σ·2^(k/2)), ``sigma_m``, the
    moment grids of its pyramid level (blocks of ``block`` × ``block`` cells), filtered with
    a Gaussian of ``s_cells`` blocks on first use."""

    def __init__(self, level: int, sigma_m: float, base: list[FloatArray], block: int, s_cells: float):
        self.level, self.sigma_m, self.block, self.s_cells = level, sigma_m, block, s_cells
        self._base = base
        self._filtered: dict[int, FloatArray] = {}
        self._weights: FloatArray | None = None

    def moment(self, k: int) -> FloatArray:
        if k not in self._filtered:
            self._filtered[k] = self._smooth(self._base[k])
        return self._filtered[k]

    def _smooth(self, values: FloatArray) -> FloatArray:
        """``ndimage.gaussian_filter(values, s_cells, mode="constant", truncate=3.0)``, to the
        bit: the same two ``correlate1d`` passes with the same weights (taken once per scale from
        a filtered impulse), over the box of nonzero cells grown by the kernel's radius only (the
        map's moments are zero where it has no points; the filter of zeros is exactly 0)."""
        r = int(3.0 * self.s_cells + 0.5)
        if self._weights is None:
            impulse = np.zeros(2 * r + 1)
            impulse[r] = 1.0
            kernel = ndimage.gaussian_filter1d(impulse, self.s_cells, mode="constant", truncate=3.0)
            self._weights = kernel[::-1]
        out = np.zeros_like(values)
        rows = np.flatnonzero(values.any(axis=1))
        if len(rows) == 0:
            return out
        cols = np.flatnonzero(values.any(axis=0))
        box = (
            slice(max(int(rows[0]) - r, 0), int(rows[-1]) + r + 1),
            slice(max(int(cols[0]) - r, 0), int(cols[-1]) + r + 1),
        )
        part = np.ascontiguousarray(values[box])
        for axis in (0, 1):
            part = ndimage.correlate1d(part, self._weights, axis, mode="constant", cval=0.0, origin=0)
        out[box] = part
        return out

    @property
    def reach(self) -> int:
        """Fine cells (chessboard distance) within which every point a sampled moment sums lies:
        the Gaussian's truncated radius (``int(3 s + 0.5)`` blocks, as ndimage takes it), the two
        bilinear corners and the blocks' own extent. A cell with no point this near samples a
        count of exactly 0 (sums and products of zeros), so it cannot be fitted at this scale."""
        r = int(3.0 * self.s_cells + 0.5)
        return r if self.block == 1 else (r + 3) * self.block

    @property
    def support_scale(self) -> float:
        """Cells (of the block grid) a Gaussian-weighted count covers: 2π s²."""
        return 2.0 * math.pi * self.s_cells**2

    def sample(
        self, which: list[int], fine_i: NDArray[np.int64], fine_j: NDArray[np.int64]
    ) -> list[FloatArray]:
        """Moments ``which`` at fine cells (i, j): bilinear between block centres, so the
        Gaussian is (nearly) centred on each fine cell, not on its block."""
        if self.block == 1:
            if len(fine_i) == self.moment(0).size:  # every cell, in order: no gather
                return [self.moment(k).reshape(-1) for k in which]
            return [self.moment(k)[fine_i, fine_j] for k in which]
        moments = [self.moment(k) for k in which]
        ax, ay = (self._axis(f, n) for f, n in zip((fine_i, fine_j), moments[0].shape, strict=True))
        return bilinear_nearest(moments, ax, ay)

    def _axis(self, fine: NDArray[np.int64], n: int) -> Axis:
        """:func:`_linear_weights` of the fine cells' centres along one axis, computed once per
        fine index (the same arithmetic per element) and gathered."""
        if len(fine) == 0:
            return _linear_weights(np.zeros(0), n)
        per = _linear_weights((np.arange(int(fine.max()) + 1) + 0.5) / self.block - 0.5, n)
        return tuple(a[fine] for a in per)  # type: ignore[return-value]


Axis = tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray]


def _linear_weights(coord: FloatArray, n: int) -> Axis:
    """Per coordinate (N,) along an axis of ``n`` samples: the two sample indices and their
    weights of order-1 interpolation with the border sample repeated, in the arithmetic of
    scipy's ``ndimage.map_coordinates(order=1, mode="nearest")`` (w₀ = 1 − frac, w₁ = 1 − w₀,
    indices clamped into the array), so :func:`bilinear_nearest` gives its values to the bit
    (``tests/planning/test_planning_terrain.py`` compares them)."""
    start = np.floor(coord)
    w0 = 1.0 - (coord - start)
    w1 = 1.0 - w0
    i0 = np.clip(start.astype(np.int64), 0, n - 1)
    i1 = np.clip(start.astype(np.int64) + 1, 0, n - 1)
    return i0, i1, w0, w1


def bilinear_nearest(values: list[FloatArray], ax: Axis, ay: Axis) -> list[FloatArray]:
    """Each (nx, ny) array of ``values`` interpolated at the points whose axis indices and
    weights are ``ax``, ``ay`` (:func:`_linear_weights`): the corners summed in
    ``map_coordinates``' order, ((v·wx)·wy) from (0, 0) to (1, 1), one gather per corner for all
    arrays at once (the C routine walks them one array and one point at a time)."""
    (x0, x1, wx0, wx1), (y0, y1, wy0, wy1) = ax, ay
    ny = values[0].shape[1]
    flat = np.stack([v.reshape(-1) for v in values])  # (K, nx·ny): one row per array
    t = np.zeros((len(values), len(x0)))
    for xi, wx in ((x0, wx0), (x1, wx1)):
        base = xi * ny
        for yi, wy in ((y0, wy0), (y1, wy1)):
            c = np.take(flat, base + yi, axis=1)
            c *= wx
            c *= wy
            t += c
    return list(t)


def _scales(base: list[FloatArray], sigma_cells: float, res: float, max_sigma: float) -> Iterator[_Scale]:
    """Moment grids at σ = σ₀·2^(k/2) (σ₀ = ``sigma_cells`` cells), up to ``max_sigma`` m
    (always at least the finest). Scale 2p uses pyramid level p (moments summed over 2^p × 2^p
    blocks) with σ₀ in blocks; scale 2p + 1 uses level p + 1 with σ₀/√2 blocks."""
    levels = [base]
    k = 0
    while True:
        octave, half = divmod(k, 2)
        s_m = sigma_cells * res * 2**octave * (math.sqrt(2.0) if half else 1.0)
        if k > 0 and s_m > max_sigma * (1 + 1e-9):
            return
        p = octave + half
        while len(levels) <= p:
            levels.append([_halve(b) for b in levels[-1]])
        s_cells = sigma_cells / math.sqrt(2.0) if half else sigma_cells
        yield _Scale(k, s_m, levels[p], 2**p, s_cells)
        k += 1


def _cell_moments(points: FloatArray, grid: Grid, weights: list[FloatArray | None]) -> list[FloatArray]:
    idx = grid.index(points)
    flat = idx[:, 0] * grid.shape[1] + idx[:, 1]
    n = grid.shape[0] * grid.shape[1]
    return [np.bincount(flat, weights=w, minlength=n).astype(np.float64).reshape(grid.shape) for w in weights]


def fit_local_planes(
    points: FloatArray,
    grid: Grid,
    sigma: float,
    max_sigma: float,
    min_support: float,
) -> LocalPlanes:
    """Gaussian-weighted local planes through ``points`` (N, 3) on ``grid`` (see module docstring).

    Per cell the smallest σ = ``sigma``·2^(k/2) <= ``max_sigma`` whose weighted support reaches
    ``min_support`` points (and, for a cell without points, whose support is centred within σ/2
    of the cell) is used. Moments are relative to the grid origin and the median height.
    """
    nx, ny = grid.shape
    res = grid.resolution
    out_h = np.zeros(nx * ny)
    out_g = np.zeros((nx * ny, 2))
    level = np.full(nx * ny, -1, dtype=np.int64)

    def result() -> LocalPlanes:
        return LocalPlanes(
            grid, out_h.reshape(grid.shape), out_g.reshape(nx, ny, 2), level.reshape(grid.shape), sigma
        )  # fmt: skip

    if len(points) == 0:
        return result()
    z_ref = float(np.median(points[:, 2]))
    x = points[:, 0] - grid.origin[0]
    y = points[:, 1] - grid.origin[1]
    z = points[:, 2] - z_ref
    base = _cell_moments(points, grid, [None, x, y, z, x * x, x * y, y * y, x * z, y * z])
    observed = base[0].reshape(-1) > 0
    fine_i, fine_j = np.divmod(np.arange(nx * ny), ny)
    sigma_cells = max(sigma / res, 0.5)
    remaining = np.arange(nx * ny)
    gap = _cells_to_points(base[0])
    for scale in _scales(base, sigma_cells, res, max_sigma):
        if not len(remaining):
            break
        rest = remaining  # the unfitted cells; those with points within the scale's reach are tried
        remaining = rest[gap[rest] <= scale.reach]
        ri, rj = fine_i[remaining], fine_j[remaining]
        n, sx, sy = scale.sample([0, 1, 2], ri, rj)
        s_m = scale.sigma_m
        with np.errstate(invalid="ignore", divide="ignore"):
            mx, my = sx / n, sy / n
        cx = (ri + 0.5) * res
        cy = (rj + 0.5) * res
        centred = np.hypot(mx - cx, my - cy) <= 0.5 * s_m
        cand = (n * scale.support_scale >= min_support) & (observed[remaining] | centred) & (n > 0)
        ri, rj, n, mx, my, cx, cy = ri[cand], rj[cand], n[cand], mx[cand], my[cand], cx[cand], cy[cand]
        m = scale.sample([3, 4, 5, 6, 7, 8], ri, rj)
        inv = 1.0 / n
        mz = m[0] * inv
        ridge = (0.05 * s_m) ** 2  # collinear support gives a flat, not a wild, plane
        sxx = m[1] * inv - mx * mx + ridge
        sxy = m[2] * inv - mx * my
        syy = m[3] * inv - my * my + ridge
        sxz = m[4] * inv - mx * mz
        syz = m[5] * inv - my * mz
        det = sxx * syy - sxy * sxy
        with np.errstate(invalid="ignore", divide="ignore"):
            gx = (syy * sxz - sxy * syz) / det
            gy = (sxx * syz - sxy * sxz) / det
        ok = np.isfinite(gx) & np.isfinite(gy)
        cells = remaining[cand][ok]
        out_h[cells] = (mz + gx * (cx - mx) + gy * (cy - my))[ok] + z_ref
        out_g[cells, 0] = gx[ok]
        out_g[cells, 1] = gy[ok]
        level[cells] = scale.level
        done = np.zeros(nx * ny, dtype=bool)
        done[cells] = True
        remaining = rest[~done[rest]]
    return result()


def _cells_to_points(count: FloatArray) -> NDArray[np.int64]:
    """Per cell (flat, nx·ny) the chessboard distance (cells) to the nearest cell holding points
    (``count`` > 0): a scale need not sample cells beyond its :attr:`_Scale.reach`."""
    has = count > 0
    if has.all():
        return np.zeros(count.size, dtype=np.int64)
    if not has.any():
        return np.full(count.size, np.iinfo(np.int64).max)
    d = ndimage.distance_transform_cdt(~has, metric="chessboard")
    return np.asarray(d, dtype=np.int64).reshape(-1)


def local_rms(
    points: FloatArray, residual: FloatArray, grid: Grid, sigma: float, max_sigma: float, min_support: float
) -> FloatArray:
    """Gaussian-weighted RMS (nx, ny) of per-point ``residual`` (N,) at the finest σ·2^(k/2) <=
    ``max_sigma`` with ``min_support`` points (0 where none)."""
    nx, ny = grid.shape
    out = np.zeros(nx * ny)
    if len(points) == 0:
        return out.reshape(grid.shape)
    base = _cell_moments(points, grid, [None, residual * residual])
    fine_i, fine_j = np.divmod(np.arange(nx * ny), ny)
    remaining = np.arange(nx * ny)
    # with min_support > 0 a cell beyond a scale's reach (count 0) is not ok there: skip it
    gap = _cells_to_points(base[0]) if min_support > 0 else np.zeros(nx * ny, dtype=np.int64)
    for scale in _scales(base, max(sigma / grid.resolution, 0.5), grid.resolution, max_sigma):
        if not len(remaining):
            break
        near = gap[remaining] <= scale.reach
        look = remaining[near]
        n, e2 = scale.sample([0, 1], fine_i[look], fine_j[look])
        ok = n * scale.support_scale >= min_support
        out[look[ok]] = np.sqrt(e2[ok] / n[ok])
        done = np.zeros(len(remaining), dtype=bool)
        done[np.flatnonzero(near)[ok]] = True
        remaining = remaining[~done]
    return out.reshape(grid.shape)


def _finest_sigma(grid: Grid, robot: RobotConfig) -> float:
    opts = robot.planner.terrain
    footprint = opts.fit_radius if opts.fit_radius > 0 else robot.radius
    return max(0.5 * footprint, grid.resolution)


def classify_ground(points: FloatArray, grid: Grid, robot: RobotConfig) -> NDArray[np.bool_]:
    """Ground mask (N,) of ``points`` (N, 3): within dh0 of the ground cells' local plane."""
    lowest, lowest_idx, _ = _cell_lowest(grid, points)
    observed = np.isfinite(lowest)
    lowest_xy = points[np.maximum(lowest_idx, 0), :2]
    ground_cells = _morphological_ground(lowest, observed, lowest_xy, grid.resolution, robot)
    if not ground_cells.any():
        ground_cells = observed
    seeds = points[lowest_idx[ground_cells]]
    opts = robot.planner.terrain
    planes_grid_fine = grid
    sigma = _finest_sigma(grid, robot)
    if sigma >= 1.5 * grid.resolution - 1e-9:  # fine cells: fit the reference on cells twice as large
        grid = Grid(grid.origin, 2 * grid.resolution, tuple(-(-n // 2) for n in grid.shape))
    planes = fit_local_planes(seeds, grid, sigma, max(opts.max_gap, 2 * grid.resolution), 3.0)
    reference = planes.at_points(points)
    if not planes.fitted.all():  # beyond every fit: the nearest ground cell's lowest point
        grid = planes_grid_fine
        flat = grid.index(points) @ np.array([grid.shape[1], 1])
        filled = _nearest_fill(np.where(ground_cells, lowest, np.nan), ground_cells)
        reference = np.where(np.isnan(reference), filled.reshape(-1)[flat], reference)
    return points[:, 2] - reference <= _ground_tolerance(robot)


#: Where a terrain cell's surface comes from (:attr:`TerrainMap.source`).
SOURCE_NONE, SOURCE_MEASURED, SOURCE_IMAGINED = 0, 1, 2


def _surface(points: FloatArray, grid: Grid, robot: RobotConfig) -> tuple[LocalPlanes, FloatArray]:
    """Local planes through ground ``points`` and the RMS residual about them per cell."""
    opts = robot.planner.terrain
    sigma = _finest_sigma(grid, robot)
    max_gap = max(opts.max_gap, 2 * grid.resolution)
    planes = fit_local_planes(points, grid, sigma, max_gap, opts.min_support)
    residual = points[:, 2] - planes.at_points(points)
    fine = np.isfinite(residual)
    rough = local_rms(points[fine], residual[fine], grid, sigma, max_gap, opts.min_support)
    return planes, rough


def build_terrain(
    points: FloatArray,
    grid: Grid,
    robot: RobotConfig,
    *,
    is_ground: NDArray[np.bool_] | None = None,
    fill: FloatArray | None = None,
    fill_confidence: float = 1.0,
) -> tuple[TerrainMap, NDArray[np.bool_]]:
    """Terrain map over ``grid`` and the ground mask of ``points`` (N, 3) in ``world``.

    ``is_ground`` (N,) skips the ground filter. ``fill`` (M, 3) are ground points of a second,
    less trusted source (the calibrated imagination): they shape the surface only where the
    first leaves cells unknown (fitted together with the first near the seam), and those cells
    get ``source`` imagined and their confidence times ``fill_confidence``.
    """
    if is_ground is None:
        is_ground = classify_ground(points, grid, robot)
    ground_pts = points[is_ground]
    planes, rough = _surface(ground_pts, grid, robot)
    known = planes.fitted
    level = planes.level
    confidence = np.where(known, 2.0 ** (-0.5 * np.maximum(level, 0)), 0.0)
    source = np.where(known, SOURCE_MEASURED, SOURCE_NONE).astype(np.uint8)
    plane_h, gradient = planes.height, planes.gradient
    if fill is not None and len(fill):
        extra = fill[~planes.fitted[tuple(grid.index(fill).T)]]
        if len(extra):
            both, rough_b = _surface(np.concatenate([ground_pts, extra]), grid, robot)
            new = both.fitted & ~known
            plane_h = np.where(new, both.height, plane_h)
            gradient = np.where(new[..., None], both.gradient, gradient)
            rough = np.where(new, rough_b, rough)
            conf_b = fill_confidence * 2.0 ** (-0.5 * np.maximum(both.level, 0))
            confidence = np.where(new, conf_b, confidence)
            source[new] = SOURCE_IMAGINED
            known = known | new
    height = _nearest_fill(plane_h, known) if known.any() else plane_h
    normal = np.concatenate([-gradient, np.ones((*grid.shape, 1))], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    slope = np.arccos(np.clip(normal[..., 2], -1.0, 1.0))
    idx = grid.index(ground_pts)
    observed = np.zeros(grid.shape, dtype=bool)
    observed[idx[:, 0], idx[:, 1]] = True

    g = robot.ground
    max_slope = math.radians(g.max_slope_deg)
    traversable = (slope <= max_slope) & (rough <= g.max_roughness) & known
    cost = (
        0.5 * np.clip(slope / max_slope, 0, 1)
        + 0.5 * np.clip(rough / g.max_roughness, 0, 1)
        + 0.5 * (1.0 - confidence)
    )
    terrain = TerrainMap(
        grid,
        height,
        normal,
        slope,
        rough,
        observed,
        known,
        traversable,
        np.clip(cost, 0.0, 1.0),
        confidence,
        source,
    )
    return terrain, is_ground
