from __future__ import annotations

import numpy as np
from scipy import ndimage

from tadreamer.planning.esdf import build_distance_field, truncated_edt_blocks, truncated_squared_edt
from tadreamer.planning.grid import Grid, bilinear, trilinear


def test_truncated_edt_is_exact_within_truncation(rng):
    mask = rng.random((30, 25, 12)) > 0.995
    K = 5
    ours = truncated_squared_edt(mask, K).astype(np.float64)
    ref = ndimage.distance_transform_edt(~mask) ** 2
    near = ref <= K * K
    assert np.allclose(ours[near], ref[near])
    assert np.all(ours[~near] > K * K)


def test_tiled_edt_blocks_match_the_whole_array_transform(rng):
    mask = rng.random((45, 38, 20)) > 0.997
    mask[3:9, 30:33, :] = True  # a wall across tile borders
    K = 4
    ref = ndimage.distance_transform_edt(~mask) ** 2
    out = np.full(mask.shape, np.inf)
    for region, values in truncated_edt_blocks(mask, K, tile=7):
        assert np.all(np.isinf(out[region]))  # blocks are disjoint
        out[region] = values
    near = ref <= K * K
    assert np.allclose(out[near], ref[near]) and np.all(out[~near] > K * K)
    # inside distances, asked for at the True voxels only
    inside = np.full(mask.shape, np.inf)
    for region, values in truncated_edt_blocks(~mask, 3, need=mask, tile=7):
        inside[region] = values
    ref_in = ndimage.distance_transform_edt(mask) ** 2
    assert np.allclose(inside[mask], np.minimum(ref_in[mask], 48))


def test_signed_distance_field_matches_scipy(rng):
    occ = rng.random((40, 33, 18)) > 0.99
    occ[10:16, 5:25, 2:12] = True
    grid = Grid((0.0, 0.0, 0.0), 0.1, occ.shape)
    field = build_distance_field(grid, occ, 0.5)
    d_out = (ndimage.distance_transform_edt(~occ) - 0.5) * 0.1
    d_in = (0.5 - ndimage.distance_transform_edt(occ)) * 0.1
    ref = np.minimum(np.where(occ, np.maximum(d_in, -0.35), d_out), 0.5)
    assert np.allclose(field.sdf, ref, atol=1e-6)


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
    d_obst = wall_world.clearance(wall_map.to_world(wall_map.obstacle_points))
    assert np.all(d_obst < 0.05)  # every obstacle point is on a box
    # ground points are the floor (and box sides below max_step): never a box top
    ground = wall_map.to_world(wall_map.ground_points)
    assert np.mean(ground[:, 2] > 0.15) < 0.005
    floor = wall_world.clearance(ground) > 0.05
    assert floor.mean() > 0.85


def test_distance_field_is_conservative_against_exact_geometry(wall_world, wall_map, rng):
    q = np.column_stack([rng.uniform(0, 12, 4000), rng.uniform(0, 8, 4000), rng.uniform(0.2, 2.5, 4000)])
    exact = wall_world.clearance(q)
    d, _ = wall_map.esdf.query(wall_map.to_local(q))
    near = (exact > 0) & (exact < wall_map.esdf.max_distance - 0.1)  # inside the truncation
    err = d[near] - exact[near]
    assert err.max() < 0.06  # never claims more room than about half a voxel
    assert err.min() > -0.15  # and within about a voxel


def test_band_field_blocks_the_wall_but_not_the_floor(wall_map):
    band = wall_map.band
    d_wall, _ = band.query(wall_map.to_local(np.array([[6.0, 4.0]])))
    d_open, _ = band.query(wall_map.to_local(np.array([[3.0, 3.0]])))
    assert d_wall[0] < 0 and d_open[0] > 0.5
    t = wall_map.terrain
    probe = wall_map.to_local(np.array([[3.0, 3.0], [-0.5, -0.5]]))
    on_floor, off_map = t.cell_values(t.traversable_terrain, probe)
    assert on_floor and not off_map  # the robot never rolls off the scanned extent


def test_the_ball_dilation_through_the_edt_is_binary_dilation(rng):
    """The imagined obstacles' margin (a ball of k voxels) through the truncated EDT gives the
    voxels ``ndimage.binary_dilation`` with that ball gives, at the array's borders too."""
    from tadreamer.planning.mapping import dilate_ball

    for _ in range(20):
        shape = tuple(int(n) for n in rng.integers(1, 50, 3))
        mask = rng.random(shape) < rng.choice([0.0005, 0.005, 0.05])
        k = int(rng.integers(1, 6))
        r = np.arange(-k, k + 1)
        ball = (r[:, None, None] ** 2 + r[None, :, None] ** 2 + r[None, None, :] ** 2) <= k * k
        assert np.array_equal(dilate_ball(mask, k), ndimage.binary_dilation(mask, structure=ball))
