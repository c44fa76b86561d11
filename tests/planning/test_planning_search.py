from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from tadreamer.planning.search import grid_shortest_path


def full_dijkstra_cost(free, s, g):
    idx = -np.ones(free.shape, int)
    nodes = np.flatnonzero(free)
    idx.reshape(-1)[nodes] = np.arange(len(nodes))
    rows, cols, w = [], [], []
    for i, j in np.argwhere(free):
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if (di or dj) and 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b]:
                    rows.append(idx[i, j])
                    cols.append(idx[a, b])
                    w.append(np.hypot(di, dj))
    G = csr_matrix((w, (rows, cols)), shape=(len(nodes),) * 2)
    return dijkstra(G, indices=idx[s])[idx[g]]


def path_cost(path):
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def test_matches_unrestricted_dijkstra_on_random_grids():
    rng = np.random.default_rng(3)
    for _ in range(5):
        free = rng.random((40, 40)) > 0.3
        free[2, 2] = free[37, 35] = True
        path = grid_shortest_path(free, (2, 2), (37, 35))
        ref = full_dijkstra_cost(free, (2, 2), (37, 35))
        if not np.isfinite(ref):
            assert path is None
            continue
        assert path is not None and np.all(free[tuple(path.T)])
        assert np.all(np.abs(np.diff(path, axis=0)) <= 1)
        assert path_cost(path) == ref or abs(path_cost(path) - ref) < 1e-9


def test_detour_around_wall_and_blocked_case():
    free = np.ones((30, 30), bool)
    free[15, :25] = False
    path = grid_shortest_path(free, (5, 5), (25, 5))
    assert path is not None and path[:, 1].max() >= 25
    free[15, :] = False
    assert grid_shortest_path(free, (5, 5), (25, 5)) is None


def test_three_dimensional_search():
    free = np.ones((12, 12, 8), bool)
    free[6, :, :5] = False
    path = grid_shortest_path(free, (2, 6, 1), (10, 6, 1))
    assert path is not None and path[:, 2].max() >= 5
