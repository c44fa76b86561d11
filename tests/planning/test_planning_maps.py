from __future__ import annotations

import numpy as np
from scipy import ndimage

from tadreamer.planning.esdf import truncated_squared_edt
from tadreamer.planning.grid import Grid, bilinear, trilinear


def test_truncated_edt_is_exact_within_truncation(rng):
    mask = rng.random((30, 25, 12)) > 0.995
    K = 5
    ours = truncated_squared_edt(mask, K).astype(np.float64)
    ref = ndimage.distance_transform_edt(~mask) ** 2
    near = ref <= K * K
    assert np.allclose(ours[near], ref[near])
    assert np.all(ours[~near] > K * K)


def test_interpolation_is_exact_for_linear_fields():
    g3 = Grid((0.0, 0.0, 0.0), 0.1, (10, 12, 8))
    cx, cy, cz = (g3.centers(a) for a in range(3))
    X, Y, Z = np.meshgrid(cx, cy, cz, indexing="ij")
    val, grad = trilinear(g3, 2 * X - Y + 0.5 * Z, np.array([[0.33, 0.41, 0.27]]))
    assert np.allclose(val, 2 * 0.33 - 0.41 + 0.5 * 0.27) and np.allclose(grad, [[2, -1, 0.5]])
    g2 = Grid((0.0, 0.0), 0.1, (10, 12))
    v2, d2 = bilinear(g2, 3 * X[:, :, 0] + Y[:, :, 0], np.array([[0.52, 0.61]]))
    assert np.allclose(v2, 3 * 0.52 + 0.61) and np.allclose(d2, [[3, 1]])


def test_floor_is_ground_and_boxes_are_obstacles(wall_world, wall_map):
    d_obst = wall_world.clearance(wall_map.obstacle_points)
    assert np.all(d_obst < 0.05)  # every obstacle point is on a box
    # ground points are the floor (and box sides below max_step): never a box top
    assert np.mean(wall_map.ground_points[:, 2] > 0.15) < 0.005
    floor = wall_world.clearance(wall_map.ground_points) > 0.05
    assert floor.mean() > 0.85


def test_distance_field_is_conservative_against_exact_geometry(wall_world, wall_map, rng):
    q = np.column_stack([rng.uniform(0, 12, 4000), rng.uniform(0, 8, 4000), rng.uniform(0.2, 2.5, 4000)])
    exact = wall_world.clearance(q)
    d, _ = wall_map.esdf.query(q)
    near = (exact > 0) & (exact < wall_map.esdf.max_distance - 0.1)  # inside the truncation
    err = d[near] - exact[near]
    assert err.max() < 0.06  # never claims more room than about half a voxel
    assert err.min() > -0.15  # and within about a voxel


def test_band_field_blocks_the_wall_but_not_the_floor(wall_map):
    band = wall_map.band
    d_wall, _ = band.query(np.array([[6.0, 4.0]]))
    d_open, _ = band.query(np.array([[3.0, 3.0]]))
    assert d_wall[0] < 0 and d_open[0] > 0.5
    t = wall_map.terrain
    on_floor, off_map = t.cell_values(t.traversable_terrain, np.array([[3.0, 3.0], [-0.5, -0.5]]))
    assert on_floor and not off_map  # the robot never rolls off the scanned extent
