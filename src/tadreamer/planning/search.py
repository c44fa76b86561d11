"""Grid path search where a straight leg collides: 2-D on the terrain, 3-D in the air.

The search is A* with the Euclidean heuristic, run as a compiled Dijkstra
(``scipy.sparse.csgraph``) over the cells that A* could ever expand: with an upper bound U on
the path cost, a cell c can lie on a cheaper path only if |c − s| + |c − g| ≤ U (step costs are
at least their length), so the graph is the free cells inside that ellipse. If the best path
found costs C > U the search repeats with U = C; if none is found U doubles until the ellipse
covers the grid. The result is the exact optimum on the grid graph, built and solved without
per-cell Python loops.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import product

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from tadreamer.frames import FloatArray
from tadreamer.planning.mapping import PlanningMap

__all__ = ["air_path", "grid_shortest_path", "ground_path", "shortcut", "straight_leg_free"]

Checker = Callable[[FloatArray], NDArray[np.bool_]]


def grid_shortest_path(
    free: NDArray[np.bool_],
    start: tuple[int, ...],
    goal: tuple[int, ...],
    cell_cost: FloatArray | None = None,
    cost_weight: float = 1.0,
) -> NDArray[np.int64] | None:
    """Cheapest 8/26-connected path (K, D) of cell indices from ``start`` to ``goal``, or None.

    Step cost = step length (cells) × (1 + cost_weight · mean cell cost of its two ends).
    ``start`` and ``goal`` are treated as free.
    """
    shape = np.asarray(free.shape)
    s = np.asarray(start, dtype=np.int64)
    g = np.asarray(goal, dtype=np.int64)
    if np.any(s < 0) or np.any(s >= shape) or np.any(g < 0) or np.any(g >= shape):
        return None
    direct = float(np.linalg.norm(s - g))
    if direct == 0:
        return s[None, :]
    offsets = np.array([o for o in product((-1, 0, 1), repeat=free.ndim) if any(o)], dtype=np.int64)
    lengths = np.linalg.norm(offsets, axis=1)
    U = 1.25 * direct + 8.0
    for _ in range(40):
        slack = 0.5 * (U - direct)
        lo = np.maximum(np.floor(np.minimum(s, g) - slack).astype(np.int64), 0)
        hi = np.minimum(np.ceil(np.maximum(s, g) + slack).astype(np.int64) + 1, shape)
        box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
        coords = np.stack(
            np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi, strict=True)], indexing="ij"), -1
        )
        ell = np.linalg.norm(coords - s, axis=-1) + np.linalg.norm(coords - g, axis=-1) <= U + 1e-9
        mask = free[box] & ell
        mask[tuple(s - lo)] = mask[tuple(g - lo)] = True
        covers_all = bool(np.all(lo == 0) and np.all(hi == shape) and ell.all())
        path, cost = _solve(
            mask, lo, s, g, offsets, lengths, None if cell_cost is None else cell_cost[box], cost_weight
        )
        if path is not None and cost <= U + 1e-9:
            return path
        if path is not None:
            U = cost
            continue
        if covers_all:
            return None
        U *= 2.0
    return None


def _solve(mask, lo, s, g, offsets, lengths, cost, weight):
    index = np.full(mask.shape, -1, dtype=np.int64)
    nodes = np.flatnonzero(mask)
    index.reshape(-1)[nodes] = np.arange(len(nodes))
    src, dst, w = [], [], []
    for off, length in zip(offsets, lengths, strict=True):
        a_sl = tuple(slice(max(0, -o), mask.shape[d] - max(0, o)) for d, o in enumerate(off))
        b_sl = tuple(slice(max(0, o), mask.shape[d] - max(0, -o)) for d, o in enumerate(off))
        ia, ib = index[a_sl], index[b_sl]
        ok = (ia >= 0) & (ib >= 0)
        src.append(ia[ok])
        dst.append(ib[ok])
        if cost is None:
            w.append(np.full(int(ok.sum()), length))
        else:
            w.append(length * (1.0 + weight * 0.5 * (cost[a_sl][ok] + cost[b_sl][ok])))
    graph = csr_matrix(
        (np.concatenate(w), (np.concatenate(src), np.concatenate(dst))), shape=(len(nodes),) * 2
    )
    si = int(index[tuple(s - lo)])
    gi = int(index[tuple(g - lo)])
    dist, pred = dijkstra(graph, directed=True, indices=si, return_predecessors=True)
    if not np.isfinite(dist[gi]):
        return None, np.inf
    chain = [gi]
    while chain[-1] != si:
        chain.append(int(pred[chain[-1]]))
    cells = np.stack(np.unravel_index(nodes[np.array(chain[::-1])], mask.shape), axis=1) + lo
    return cells, float(dist[gi])


def straight_leg_free(p0: FloatArray, p1: FloatArray, check: Checker, step: float) -> bool:
    """True when every sample (spacing <= step) of the segment p0→p1 passes ``check``."""
    n = max(2, int(np.ceil(np.linalg.norm(p1 - p0) / step)) + 1)
    pts = p0[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (p1 - p0)[None, :]
    return bool(np.all(check(pts)))


def shortcut(path: FloatArray, check: Checker, step: float) -> FloatArray:
    """String-pull a polyline (K, D): keep a vertex only where the straight line past it collides."""
    if len(path) <= 2:
        return path
    keep = [0]
    i = 0
    while i < len(path) - 1:
        j = i + 1
        while j + 1 < len(path) and straight_leg_free(path[i], path[j + 1], check, step):
            j += 1
        keep.append(j)
        i = j
    return path[keep]


def ground_checker(world: PlanningMap, clearance: float) -> Checker:
    """Rolling body fits: band distance >= clearance at (N, ≥2) points."""

    def check(pts: FloatArray) -> NDArray[np.bool_]:
        return world.band.query(pts)[0] >= clearance

    return check


def air_checker(world: PlanningMap, clearance: float, min_height: float) -> Checker:
    """Flying body fits: 3-D distance >= clearance and at least ``min_height`` above the terrain."""

    def check(pts: FloatArray) -> NDArray[np.bool_]:
        h, _ = world.terrain.height_at(pts)
        return (world.esdf.query(pts)[0] >= clearance) & (pts[:, 2] - h >= min_height)

    return check


def ground_path(
    world: PlanningMap, start: FloatArray, goal: FloatArray, clearance: float
) -> FloatArray | None:
    """Terrain-cost 2-D path (K, 2) m from start to goal (x, y), shortcut; None if blocked."""
    grid = world.terrain.grid
    free = world.band.sdf >= clearance
    s = tuple(int(v) for v in grid.index(start[None, :2])[0])
    g = tuple(int(v) for v in grid.index(goal[None, :2])[0])
    cells = grid_shortest_path(free, s, g, world.terrain.cost, cost_weight=2.0)
    if cells is None:
        return None
    pts = grid.center_of(cells)
    pts[0], pts[-1] = start[:2], goal[:2]
    return shortcut(pts, ground_checker(world, clearance), 0.5 * grid.resolution)


def air_path(
    world: PlanningMap,
    start: FloatArray,
    goal: FloatArray,
    clearance: float,
    min_height: float,
    resolution: float,
) -> FloatArray | None:
    """3-D path (K, 3) m on a coarse voxel grid (edge ≈ ``resolution``), shortcut; None if blocked."""
    grid = world.esdf.grid
    k = max(1, int(np.round(resolution / grid.resolution)))
    sdf = world.esdf.sdf[::k, ::k, ::k]
    centers = [grid.centers(a)[::k] for a in range(3)]
    h = world.terrain.height[::k, ::k]
    free = (sdf >= clearance) & (
        centers[2][None, None, :] - h[:, :, None] >= min_height - 0.5 * k * grid.resolution
    )
    cost = np.clip((world.esdf.max_distance - sdf) / world.esdf.max_distance, 0.0, 1.0)
    s = tuple(int(v) for v in np.clip(grid.index(start[None])[0] // k, 0, np.asarray(free.shape) - 1))
    g = tuple(int(v) for v in np.clip(grid.index(goal[None])[0] // k, 0, np.asarray(free.shape) - 1))
    cells = grid_shortest_path(free, s, g, cost, cost_weight=1.0)
    if cells is None:
        return None
    pts = np.stack([centers[a][cells[:, a]] for a in range(3)], axis=1)
    pts[0], pts[-1] = start, goal
    return shortcut(
        pts, air_checker(world, clearance, min_height - 0.5 * k * grid.resolution), 0.5 * grid.resolution
    )
