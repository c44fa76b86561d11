"""Vectorised ray–primitive intersections (no scene knowledge; the scene composes them).

Every function takes ray origins ``o`` (N, 3) and directions ``d`` (N, 3, not necessarily unit)
in ``world`` coordinates and returns the ray parameter ``t`` (N,) of the first hit in front of the
origin (``p = o + t·d``; ``inf`` where the ray misses) and the unit outward surface normal (N, 3)
at that hit (undefined where ``t`` is inf). Analytic solutions for planes, boxes and cylinders;
heightfields are found by marching along the ray and refining the first sign change by bisection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tadreamer.frames import FloatArray

#: Hits closer than this to the origin are ignored (avoids self-intersection at the surface).
T_EPS = 1e-6


@dataclass(frozen=True, eq=False)
class RayHits:
    """Closest hits of N rays: ``t`` (N,) ray parameter (inf = miss), ``normal`` (N, 3) unit,
    ``index`` (N,) int index of the primitive hit (−1 = miss)."""

    t: FloatArray
    normal: FloatArray
    index: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.index >= 0

    def points(self, origins: FloatArray, dirs: FloatArray) -> FloatArray:
        """Hit points (N, 3); NaN where the ray missed."""
        t = np.where(self.hit, self.t, np.nan)
        return origins + t[:, None] * dirs


def closest(candidates: list[tuple[FloatArray, FloatArray]], n: int) -> RayHits:
    """Reduce per-primitive (t, normal) results to the nearest hit per ray (ties: the first)."""
    t_best = np.full(n, np.inf)
    index = np.full(n, -1, dtype=np.int64)
    for k, (t, _) in enumerate(candidates):
        better = t < t_best
        t_best = np.where(better, t, t_best)
        index[better] = k
    normal = np.zeros((n, 3))  # the winner's normal, copied once per primitive
    for k, (_, nrm) in enumerate(candidates):
        rows = np.nonzero(index == k)[0]
        if len(rows):
            normal[rows] = nrm[rows]
    return RayHits(t_best, normal, index)


def _front(t: FloatArray) -> FloatArray:
    return np.where(np.isfinite(t) & (t > T_EPS), t, np.inf)


def ray_horizontal_plane(
    o: FloatArray,
    d: FloatArray,
    height: float,
    bounds: tuple[float, float, float, float] | None = None,
    facing_up: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Plane ``z = height``, optionally limited to ``bounds = (xmin, xmax, ymin, ymax)``.

    Two-sided for hits; the returned normal is +z (``facing_up``) or −z.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _front((height - o[:, 2]) / d[:, 2])
    if bounds is not None:
        x = o[:, 0] + np.where(np.isfinite(t), t, 0.0) * d[:, 0]
        y = o[:, 1] + np.where(np.isfinite(t), t, 0.0) * d[:, 1]
        inside = (x >= bounds[0]) & (x <= bounds[1]) & (y >= bounds[2]) & (y <= bounds[3])
        t = np.where(inside, t, np.inf)
    normal = np.zeros_like(o)
    normal[:, 2] = 1.0 if facing_up else -1.0
    return t, normal


def _yaw_matrix(yaw: float) -> FloatArray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _sphere_candidates(o: FloatArray, d: FloatArray, center: FloatArray, radius: float) -> np.ndarray:
    """Indices of rays whose line passes within ``radius`` of ``center`` ahead of the origin
    (a cheap bound that lets exact tests run on a few rays only)."""
    r2 = radius * radius
    if len(o) and np.all(o == o[0]):  # one camera's rays share an origin: one matrix-vector product
        oc = center - o[0]
        oc2 = float(oc @ oc)
        if oc2 <= r2:
            return np.arange(len(o))
        along = d @ oc
        ahead = np.nonzero(along > 0)[0]  # the rest cannot pass: |d|² only for these
        a, da = along[ahead], d[ahead]
        return ahead[a * a >= (oc2 - r2) * np.einsum("ij,ij->i", da, da)]
    dd = np.einsum("ij,ij->i", d, d)
    oc = center - o
    along = np.einsum("ij,ij->i", oc, d)
    oc2 = np.einsum("ij,ij->i", oc, oc)
    return np.nonzero((oc2 - along * along / dd <= r2) & ((along > 0) | (oc2 <= r2)))[0]


def ray_box(
    o: FloatArray, d: FloatArray, center: FloatArray, half: FloatArray, yaw: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Box with half-extents ``half`` (3,), centred at ``center``, rotated by ``yaw`` about +z.

    Slab method in the box's own axes, on the rays that pass the bounding sphere; rays starting
    inside the box report no hit.
    """
    n = len(o)
    t = np.full(n, np.inf)
    normal = np.zeros((n, 3))
    rows = _sphere_candidates(o, d, center, float(np.linalg.norm(half)))
    if len(rows) == 0:
        return t, normal
    everything = len(rows) == n  # big boxes (walls) see every ray: skip the gathers
    R = _yaw_matrix(yaw)
    ol = ((o if everything else o[rows]) - center) @ R  # world → box axes (p_l = Rᵀ p)
    dl = (d if everything else d[rows]) @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dl  # ±inf on axis-parallel rays: IEEE arithmetic gives the right slabs
        t1 = (-half - ol) * inv
        t2 = (half - ol) * inv
    tmin_axis = np.fmin(t1, t2)
    tmax_axis = np.fmax(t1, t2)
    # Per-axis maxima and minima as element-wise chains: the same values as .max/.min(axis=1)
    # (NaN propagates alike), without numpy's slow reductions over a length-3 axis.
    t_near = np.maximum(np.maximum(tmin_axis[:, 0], tmin_axis[:, 1]), tmin_axis[:, 2])
    t_far = np.minimum(np.minimum(tmax_axis[:, 0], tmax_axis[:, 1]), tmax_axis[:, 2])
    hit = (t_near <= t_far) & (t_near > T_EPS)
    hit_rows = np.nonzero(hit)[0]
    t[rows[hit_rows]] = t_near[hit_rows]
    axis = np.argmax(tmin_axis[hit_rows], axis=1)
    local = np.zeros((len(hit_rows), 3))
    local[np.arange(len(hit_rows)), axis] = -np.sign(dl[hit_rows, axis])
    normal[rows[hit_rows]] = local @ R.T
    return t, normal


def ray_vertical_cylinder(
    o: FloatArray, d: FloatArray, center_xy: FloatArray, radius: float, z0: float, z1: float
) -> tuple[FloatArray, FloatArray]:
    """Closed vertical cylinder (side and both caps) of ``radius`` between ``z0`` and ``z1``,
    solved exactly on the rays that pass its bounding sphere."""
    n = len(o)
    centre = np.array([center_xy[0], center_xy[1], 0.5 * (z0 + z1)])
    rows = _sphere_candidates(o, d, centre, math.hypot(radius, 0.5 * (z1 - z0)))
    t_all = np.full(n, np.inf)
    normal_all = np.zeros((n, 3))
    if len(rows) == 0:
        return t_all, normal_all
    if len(rows) < n:
        o, d = o[rows], d[rows]
    ox, oy = o[:, 0] - center_xy[0], o[:, 1] - center_xy[1]
    dx, dy = d[:, 0], d[:, 1]
    a = dx * dx + dy * dy
    b = 2.0 * (ox * dx + oy * dy)
    c = ox * ox + oy * oy - radius * radius
    disc = b * b - 4.0 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        t_side = _front((-b - root) / (2.0 * a))
    z_side = o[:, 2] + np.where(np.isfinite(t_side), t_side, 0.0) * d[:, 2]
    t_side = np.where((z_side >= z0) & (z_side <= z1), t_side, np.inf)
    normal = np.zeros_like(o)
    finite = np.isfinite(t_side)
    normal[finite, 0] = (ox[finite] + t_side[finite] * dx[finite]) / radius
    normal[finite, 1] = (oy[finite] + t_side[finite] * dy[finite]) / radius
    best = t_side
    for height, sign in ((z1, 1.0), (z0, -1.0)):
        with np.errstate(divide="ignore", invalid="ignore"):
            t_cap = _front((height - o[:, 2]) / d[:, 2])
        tt = np.where(np.isfinite(t_cap), t_cap, 0.0)
        r2 = (ox + tt * dx) ** 2 + (oy + tt * dy) ** 2
        t_cap = np.where(r2 <= radius * radius, t_cap, np.inf)
        better = t_cap < best
        best = np.where(better, t_cap, best)
        normal[better] = (0.0, 0.0, sign)
    t_all[rows] = best
    normal_all[rows] = normal
    return t_all, normal_all


@dataclass(frozen=True, eq=False)
class HeightGrid:
    """Heights (ny, nx) in metres on a regular grid: sample (i, j) sits at
    ``(x0 + j·cell, y0 + i·cell)``. Bilinear in between; clamped to the edge values outside."""

    x0: float
    y0: float
    cell: float
    heights: FloatArray

    @property
    def z_min(self) -> float:
        return float(self.heights.min())

    @property
    def z_max(self) -> float:
        return float(self.heights.max())

    def _cells(self, x: FloatArray, y: FloatArray) -> tuple[np.ndarray, np.ndarray, FloatArray, FloatArray]:
        ny, nx = self.heights.shape
        gx = np.clip((x - self.x0) / self.cell, 0.0, nx - 1.0)
        gy = np.clip((y - self.y0) / self.cell, 0.0, ny - 1.0)
        j = np.minimum(gx.astype(np.int64), nx - 2)
        i = np.minimum(gy.astype(np.int64), ny - 2)
        return i, j, gx - j, gy - i

    def height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Bilinear height at (x, y) (any matching shapes)."""
        i, j, fx, fy = self._cells(x, y)
        h = self.heights.ravel()
        k = i * self.heights.shape[1] + j
        top = h[k] + fx * (h[k + 1] - h[k])
        k += self.heights.shape[1]
        bottom = h[k] + fx * (h[k + 1] - h[k])
        return top + fy * (bottom - top)

    def gradient(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(∂h/∂x, ∂h/∂y) of the bilinear interpolant (0 outside the grid, where h is clamped)."""
        i, j, fx, fy = self._cells(x, y)
        h = self.heights
        dhdx = ((h[i, j + 1] - h[i, j]) * (1.0 - fy) + (h[i + 1, j + 1] - h[i + 1, j]) * fy) / self.cell
        dhdy = ((h[i + 1, j] - h[i, j]) * (1.0 - fx) + (h[i + 1, j + 1] - h[i, j + 1]) * fx) / self.cell
        ny, nx = h.shape
        x_in = (x >= self.x0) & (x <= self.x0 + (nx - 1) * self.cell)
        y_in = (y >= self.y0) & (y <= self.y0 + (ny - 1) * self.cell)
        return np.where(x_in, dhdx, 0.0), np.where(y_in, dhdy, 0.0)

    def normal(self, x: FloatArray, y: FloatArray) -> FloatArray:
        gx, gy = self.gradient(x, y)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)


def ray_heightfield(
    o: FloatArray,
    d: FloatArray,
    grid: HeightGrid,
    t_max: float | FloatArray,
    max_step: float = 0.1,
    max_steps: int = 192,
    bisections: int = 14,
) -> tuple[FloatArray, FloatArray]:
    """First crossing of the ray below the surface ``z = h(x, y)``, for ``t`` in (0, t_max].

    March from where the ray enters the slab ``[z_min, z_max]`` to where it leaves it (or
    ``t_max``, a scalar or one limit per ray), in steps of at most ``max_step`` metres along the
    ray (the step count is capped at ``max_steps``, so very long grazing segments are sampled more
    coarsely); the first sign change of ``f(t) = z(t) − h(x(t), y(t))`` is refined by bisection.
    Rays starting below the surface report no hit. The loop runs over steps; each step is
    vectorised over the rays still marching.
    """
    n = len(o)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo_slab = (grid.z_max + 1e-9 - o[:, 2]) / d[:, 2]
        t_hi_slab = (grid.z_min - 1e-9 - o[:, 2]) / d[:, 2]
    flat = d[:, 2] == 0.0
    in_slab = (o[:, 2] <= grid.z_max) & (o[:, 2] >= grid.z_min)
    t_enter = np.where(flat, np.where(in_slab, 0.0, np.inf), np.minimum(t_lo_slab, t_hi_slab))
    t_exit = np.where(flat, np.where(in_slab, np.inf, -np.inf), np.maximum(t_lo_slab, t_hi_slab))
    t_enter = np.maximum(t_enter, 0.0)
    t_exit = np.minimum(t_exit, t_max)
    speed = np.linalg.norm(d, axis=1)
    t = np.full(n, np.inf)
    idx = np.nonzero((t_enter < t_exit) & (speed > 0))[0]
    if len(idx) == 0:
        return t, np.zeros_like(o)

    def f(tt: FloatArray, oo: FloatArray, dd: FloatArray) -> FloatArray:
        x = oo[:, 0] + tt * dd[:, 0]
        y = oo[:, 1] + tt * dd[:, 1]
        return oo[:, 2] + tt * dd[:, 2] - grid.height(x, y)

    t0 = t_enter[idx]
    steps = np.clip(np.ceil((t_exit[idx] - t0) * speed[idx] / max_step), 1, max_steps)
    dt = (t_exit[idx] - t0) / steps
    lo = np.full(len(idx), np.nan)
    hi = np.full(len(idx), np.nan)
    # Compacted state of the rays still marching: row into idx, origin, direction, last t.
    live = np.nonzero(f(t0, o[idx], d[idx]) > 0.0)[0]
    lo_o, lo_d, prev = o[idx[live]], d[idx[live]], t0[live]
    k = 0
    while len(live):
        k += 1
        tk = t0[live] + k * dt[live]
        crossed = f(tk, lo_o, lo_d) <= 0.0
        lo[live[crossed]] = prev[crossed]
        hi[live[crossed]] = tk[crossed]
        keep = ~crossed & (k < steps[live])
        live, lo_o, lo_d, prev = live[keep], lo_o[keep], lo_d[keep], tk[keep]
    found = np.nonzero(np.isfinite(hi))[0]
    if len(found):
        a, b = lo[found], hi[found]
        oo, dd = o[idx[found]], d[idx[found]]
        for _ in range(bisections):
            mid = 0.5 * (a + b)
            below = f(mid, oo, dd) <= 0.0
            b = np.where(below, mid, b)
            a = np.where(below, a, mid)
        t_found = 0.5 * (a + b)
        t[idx[found]] = np.where(t_found > T_EPS, t_found, np.inf)
    hit = np.isfinite(t)
    normal = np.zeros_like(o)
    if np.any(hit):
        p = o[hit] + t[hit, None] * d[hit]
        normal[hit] = grid.normal(p[:, 0], p[:, 1])
    return t, normal
