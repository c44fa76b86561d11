"""Terrain: local plane fits, roughness about the plane, the ground filter, real airborne LiDAR."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree

from tadreamer.io import read_cloud
from tadreamer.planning import RobotConfig, build_map, plan
from tadreamer.planning.config import airborne_lidar_robot
from tadreamer.planning.grid import Grid
from tadreamer.planning.terrain import build_terrain, classify_ground, fit_local_planes
from tadreamer.types import PointCloud, Waypoints


def test_local_planes_are_exact_fill_holes_and_never_extrapolate(rng):
    xy = rng.uniform(0.0, 20.0, size=(3000, 2))
    xy = xy[np.hypot(xy[:, 0] - 10, xy[:, 1] - 10) > 2.0]  # a hole of 4 m across
    z = 0.3 * xy[:, 0] - 0.1 * xy[:, 1] + 5.0
    grid = Grid((-2.0, -2.0), 0.5, (48, 48))  # 2 m beyond the data on every side
    planes = fit_local_planes(np.column_stack([xy, z]), grid, 0.5, 2.0, 6.0)
    cx, cy = np.meshgrid(grid.centers(0), grid.centers(1), indexing="ij")
    ok = planes.fitted
    assert np.allclose(planes.height[ok], (0.3 * cx - 0.1 * cy + 5.0)[ok], atol=0.02)
    assert np.allclose(planes.gradient[ok], [0.3, -0.1], atol=0.01)
    assert ok[grid.index(np.array([[10.0, 10.0]]))[0][0], grid.index(np.array([[10.0, 10.0]]))[0][1]]
    outside = (cx < -1.0) | (cy < -1.0) | (cx > 21.0) | (cy > 21.0)
    assert not ok[outside].any()  # beyond the scan's edge nothing is made up


def test_roughness_is_about_the_local_plane_not_the_height_spread(rng):
    # a smooth 30° slope with 1 cm noise is steep but not rough; bumps of 6 cm are rough
    xy = np.stack(np.meshgrid(np.arange(0, 8, 0.05), np.arange(0, 8, 0.05), indexing="ij"), -1).reshape(-1, 2)
    slope = math.tan(math.radians(30))
    z = slope * xy[:, 0] + rng.normal(0, 0.01, len(xy))
    grid = Grid.covering([0, 0], [8, 8], 0.1)
    robot = RobotConfig()
    terrain, is_ground = build_terrain(np.column_stack([xy, z]), grid, robot)
    inner = (slice(10, -10), slice(10, -10))
    assert is_ground.all()
    assert np.allclose(terrain.slope[inner], math.radians(30), atol=math.radians(1.5))
    assert np.median(terrain.roughness[inner]) == pytest.approx(0.01, abs=0.004)
    bumps = 0.06 * np.sign(np.sin(2 * np.pi * xy[:, 0] / 0.4) * np.sin(2 * np.pi * xy[:, 1] / 0.4))
    rough, _ = build_terrain(np.column_stack([xy, bumps]), grid, robot)
    assert np.median(rough.roughness[inner]) > robot.ground.max_roughness


def test_ground_filter_keeps_hills_and_banks_and_removes_a_house_on_the_hill():
    res = 0.1
    x, y = np.meshgrid(np.arange(0, 30, res), np.arange(0, 20, res), indexing="ij")
    hill = 2.0 * np.exp(-((x - 10) ** 2 + (y - 10) ** 2) / 18.0)  # 2 m high, up to 25°
    bank = np.where((x > 18) & (x < 28) & (y > 4) & (y < 8), 1.0, 0.0)  # a 1 m terrace...
    ramp = np.clip((x - 18) / 3.0, 0, 1) * ((y >= 8) & (y < 12) & (x > 18) & (x < 28))
    ground_z = hill + np.maximum(bank, ramp)  # ...joined to the ground by a ramp
    house = (np.abs(x - 10) < 1.0) & (np.abs(y - 10) < 1.5)  # 2 × 3 m, 2.5 m tall, on the hill top
    z = np.where(house, ground_z + 2.5, ground_z)
    pts = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    grid = Grid.covering([-0.5, -0.5], [30.5, 20.5], res)
    ground = classify_ground(pts, grid, RobotConfig())
    house = house.ravel()
    assert not np.any(ground[house])
    # the hill, the terrace and its ramp are ground; only a rim of the local plane's width
    # along the terrace's 1 m cliffs is not (the plane smooths over the drop; a cliff is
    # lethal for the robot either way)
    drop = ndimage.maximum_filter(ground_z, size=9) - ndimage.minimum_filter(ground_z, size=9)
    rim = (drop > 0.5).ravel()  # within 0.4 m of a cliff
    assert np.all(ground[~house & ~rim])
    assert np.mean(ground[rim]) > 0.5


def _load_isprs(root, name: str) -> tuple[np.ndarray, np.ndarray]:
    full = read_cloud(root / "pcl_isprs_terrain" / f"{name}-utm.pcd", frame="world").points.astype(np.float64)
    ref = read_cloud(root / "pcl_isprs_terrain" / f"{name}-utm-ground.pcd", frame="world").points
    is_ref = cKDTree(ref.astype(np.float64)).query(full)[0] < 1e-3
    origin = np.array([np.median(full[:, 0]), np.median(full[:, 1]), full[:, 2].min()])
    return full - origin, is_ref  # UTM → local metres (float64 before subtracting)


def test_isprs_airborne_ground_filter_and_a_mission(shared_data):
    pts, truth = _load_isprs(shared_data, "samp61")
    robot = airborne_lidar_robot()
    world = build_map(PointCloud(pts, frame="world"), robot)
    ground = world.ground_mask
    precision = np.sum(ground & truth) / ground.sum()
    recall = np.sum(ground & truth) / truth.sum()
    assert precision > 0.99 and recall > 0.97, (precision, recall)
    # a ground mission across the site, judged against the reference: no reference obstacle
    # point (more than max_step above the reference ground) inside the body
    free = world.band.sdf >= robot.radius + robot.planner.safety_margin
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))
    largest = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    cells = world.terrain.grid.center_of(np.argwhere(labels == largest))
    targets = np.array([[-150.0, -150.0], [-50.0, -100.0], [50.0, -150.0]])
    xy = cells[cKDTree(cells).query(targets)[1]]
    z = world.terrain.height_at(xy)[0] + robot.ride_height  # ground waypoints are on the ground
    wps = Waypoints.from_arrays("world", [0, 1, 2], np.column_stack([xy, z]))
    result = plan(world, wps, robot)
    assert result.metrics.length_m > 150
    P = result.trajectory.position
    assert result.metrics.max_ground_curvature_inv_m <= robot.ground.max_curvature * 1.01
    obstacles = pts[~truth]
    ref_tree = cKDTree(pts[truth, :2])
    near = cKDTree(obstacles[:, :2]).query_ball_point(P[:, :2], robot.radius)
    for p, idx in zip(P, near, strict=True):
        if idx:
            h = np.median(pts[truth][ref_tree.query(p[:2], k=5)[1], 2])
            z = obstacles[idx, 2]
            assert not np.any((z > h + robot.ground.max_step) & (z < p[2] + robot.body_height / 2))


def test_the_moment_sampler_is_map_coordinates_to_the_bit(rng):
    """The pyramid's bilinear sampler (one gather per corner for all moments) gives what
    ``ndimage.map_coordinates(order=1, mode="nearest")`` gave, bit for bit, at the grid's edges
    and beyond them (fine cells past the last block), on one-block axes too."""
    from tadreamer.planning.terrain import _linear_weights, bilinear_nearest

    for trial in range(60):
        blocks = (int(rng.integers(1, 30)), int(rng.integers(1, 30)))
        block = int(rng.choice([2, 4, 8]))
        n_values = int(rng.integers(1, 7))
        values = [rng.normal(size=blocks) * 10.0 ** rng.integers(-3, 4) for _ in range(n_values)]
        if trial % 3 == 0:
            values = [np.where(rng.random(blocks) < 0.5, 0.0, v) for v in values]
        fine = tuple(b * block + int(rng.integers(0, block)) for b in blocks)
        fi, fj = np.divmod(np.arange(fine[0] * fine[1]), fine[1])
        pick = rng.random(len(fi)) < 0.5
        fi, fj = fi[pick], fj[pick]
        coords = np.stack([(fi + 0.5) / block - 0.5, (fj + 0.5) / block - 0.5])
        want = [ndimage.map_coordinates(v, coords, order=1, mode="nearest") for v in values]
        ax = _linear_weights(coords[0], blocks[0])
        ay = _linear_weights(coords[1], blocks[1])
        for w, g in zip(want, bilinear_nearest(values, ax, ay), strict=True):
            assert np.array_equal(w.view(np.int64), np.ascontiguousarray(g).view(np.int64))


def test_skipping_cells_beyond_a_scales_reach_changes_no_fit(rng, monkeypatch):
    """Plane fits and roughness sample, per scale, only cells with points within its reach: the
    same heights, gradients, levels and roughness as trying every unfitted cell at every scale,
    bit for bit, on sparse clumps with wide gaps (where most cells are never fitted)."""
    import tadreamer.planning.terrain as terrain

    centres = rng.uniform(0.0, 30.0, size=(6, 2))
    xy = np.concatenate([c + rng.normal(0.0, 0.4, size=(150, 2)) for c in centres])
    pts = np.column_stack([xy, 0.1 * xy[:, 0] + rng.normal(0.0, 0.02, len(xy))])
    grid = Grid((-2.0, -2.0), 0.1, (340, 340))
    residual = rng.normal(0.0, 0.03, len(pts))
    fast = fit_local_planes(pts, grid, 0.15, 2.0, 6.0)
    # a tiny support: any nonzero count is enough, so a reach too short would show
    fast_rms = terrain.local_rms(pts, residual, grid, 0.15, 2.0, 1e-9)
    monkeypatch.setattr(terrain, "_cells_to_points", lambda count: np.zeros(count.size, dtype=np.int64))
    full = fit_local_planes(pts, grid, 0.15, 2.0, 6.0)
    full_rms = terrain.local_rms(pts, residual, grid, 0.15, 2.0, 1e-9)
    assert 0 < fast.fitted.sum() < 0.5 * grid.shape[0] * grid.shape[1]
    for a, b in ((fast.height, full.height), (fast.gradient, full.gradient), (fast_rms, full_rms)):
        assert np.array_equal(a.view(np.int64), b.view(np.int64))
    assert np.array_equal(fast.level, full.level)


def test_the_cropped_moment_filter_is_gaussian_filter_to_the_bit(rng):
    """A scale's moments are filtered over the box of nonzero cells only, with weights made once
    per scale: bit for bit ``ndimage.gaussian_filter(mode="constant", truncate=3)`` (zeros'
    signs included), sparse or dense, at the borders too."""
    from tadreamer.planning.terrain import _Scale

    for _ in range(60):
        shape = (int(rng.integers(1, 60)), int(rng.integers(1, 60)))
        values = np.zeros(shape)
        some = rng.random(shape) < rng.choice([0.0, 0.002, 0.02, 0.3, 1.0])
        values[some] = rng.normal(size=int(some.sum())) * 10.0 ** rng.integers(-3, 3)
        s = float(rng.choice([0.5, 1.0, 1.5 / math.sqrt(2.0), 1.5, 3.0]))
        want = ndimage.gaussian_filter(values, s, mode="constant", truncate=3.0)
        got = _Scale(0, 0.1, [values], 1, s).moment(0)
        assert np.array_equal(want.view(np.int64), got.view(np.int64))
