"""Ray–primitive intersections against exact geometry: hits lie on the surface, nothing is skipped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tadreamer.sim.raycast import (
    HeightGrid,
    closest,
    ray_box,
    ray_heightfield,
    ray_horizontal_plane,
)
from tadreamer.sim.scene import Box, Cylinder, Terrain


def _rays_towards(
    rng: np.random.Generator, target: np.ndarray, n: int, spread: float
) -> tuple[np.ndarray, np.ndarray]:
    origins = target + rng.normal(0.0, 1.0, (n, 3)) * 6.0
    aim = target + rng.normal(0.0, spread, (n, 3))
    dirs = (aim - origins) * rng.uniform(0.3, 3.0, (n, 1))  # directions need not be unit length
    return origins, dirs


def test_box_hit_on_axis_and_normal():
    o = np.array([[-5.0, 0.0, 0.0], [0.0, 0.0, 5.0]])
    d = np.array([[2.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    t, n = ray_box(o, d, np.zeros(3), np.array([0.5, 1.0, 2.0]))
    np.testing.assert_allclose(t, [4.5 / 2.0, 3.0])
    np.testing.assert_allclose(n, [[-1, 0, 0], [0, 0, 1]], atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.4, -1.2])
def test_box_hits_lie_on_the_surface_and_rays_outside_miss(rng, yaw):
    box = Box(name="b", center=(1.0, -0.5, 0.7), size=(1.2, 0.6, 1.4), yaw=yaw)
    o, d = _rays_towards(rng, np.array(box.center), 2000, 0.8)
    outside = box.signed_distance(o) > 1e-6
    o, d = o[outside], d[outside]
    t, n = box.intersect(o, d, 1e9)
    hit = np.isfinite(t)
    assert 0.2 < hit.mean() < 0.95
    p = o[hit] + t[hit, None] * d[hit]
    np.testing.assert_allclose(box.signed_distance(p), 0.0, atol=1e-9)
    # normals point back towards the ray origin's side and are unit length
    assert np.all(np.einsum("ij,ij->i", n[hit], d[hit]) < 0)
    np.testing.assert_allclose(np.linalg.norm(n[hit], axis=1), 1.0)
    # a miss means the whole ray stays outside: sample it densely
    miss = np.nonzero(~hit)[0][:200]
    s = np.linspace(0.0, 20.0, 4000)
    for i in miss:
        assert box.signed_distance(o[i] + s[:, None] * d[i]).min() > -1e-9


def test_ray_starting_inside_a_box_reports_no_hit():
    t, _ = ray_box(np.zeros((1, 3)), np.array([[1.0, 0.2, 0.1]]), np.zeros(3), np.ones(3))
    assert np.isinf(t[0])


def test_cylinder_hits_on_surface_including_caps(rng):
    cyl = Cylinder(name="c", center_xy=(0.5, 0.2), radius=0.4, z0=0.0, z1=1.5)
    o, d = _rays_towards(rng, np.array([0.5, 0.2, 0.75]), 3000, 0.5)
    outside = cyl.signed_distance(o) > 1e-6
    t, n = cyl.intersect(o[outside], d[outside], 1e9)
    hit = np.isfinite(t)
    p = o[outside][hit] + t[hit, None] * d[outside][hit]
    np.testing.assert_allclose(cyl.signed_distance(p), 0.0, atol=1e-9)
    caps = np.abs(n[hit, 2]) > 0.5
    assert caps.any() and (~caps).any()


def test_bounded_plane_and_range_limit():
    o = np.array([[0.0, 0.0, 1.0], [5.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    t, n = ray_horizontal_plane(o, d, 0.0, bounds=(-1.0, 1.0, -1.0, 1.0))
    assert t[0] == pytest.approx(1.0) and np.isinf(t[1]) and np.isinf(t[2])
    assert n[0, 2] == 1.0


def test_heightfield_matches_an_analytic_tilted_plane(rng):
    # z = 0.2 x − 0.1 y + 0.3 is exactly bilinear, so marching + bisection must find the plane.
    terrain = Terrain.from_function(lambda x, y: 0.2 * x - 0.1 * y + 0.3, (-20, 20, -20, 20), 0.25, name="t")
    o = np.column_stack([rng.uniform(-3, 3, 500), rng.uniform(-3, 3, 500), rng.uniform(2.0, 4.0, 500)])
    d = np.column_stack([rng.uniform(-1, 1, 500), rng.uniform(-1, 1, 500), -rng.uniform(0.2, 1.0, 500)])
    t, normal = terrain.intersect(o, d, 100.0)
    n_plane = np.array([-0.2, 0.1, 1.0])
    t_exact = (0.3 - o @ n_plane) / (d @ n_plane)
    p_exact = o + t_exact[:, None] * d
    on_grid = (np.abs(p_exact[:, :2]) < 20).all(axis=1) & (t_exact > 0) & (t_exact < 100)
    assert on_grid.mean() > 0.9
    np.testing.assert_allclose(t[on_grid], t_exact[on_grid], atol=2e-5)  # bisection resolution
    unit = n_plane / np.linalg.norm(n_plane)
    np.testing.assert_allclose(normal[on_grid], np.tile(unit, (int(on_grid.sum()), 1)), atol=1e-9)


def test_heightfield_finds_the_first_crossing_of_bumpy_ground(rng):
    def h(x, y):
        return 0.15 * np.sin(2.0 * x) * np.cos(1.5 * y)

    grid = Terrain.from_function(h, (-15, 15, -15, 15), 0.05, name="t").grid
    o = np.column_stack([np.zeros(400), np.zeros(400), np.full(400, 0.3)])
    ang = rng.uniform(-math.pi, math.pi, 400)
    dz = -rng.uniform(0.03, 0.6, 400)
    d = np.column_stack([np.cos(ang), np.sin(ang), dz])
    t, _ = ray_heightfield(o, d, grid, 40.0)
    hit = np.isfinite(t)
    assert hit.mean() > 0.95
    p = o[hit] + t[hit, None] * d[hit]
    np.testing.assert_allclose(p[:, 2], grid.height(p[:, 0], p[:, 1]), atol=1e-5)
    # the ray stays above the ground before the reported hit (no tunnelling through bumps)
    s = np.linspace(0.0, 1.0, 300)[:-1]
    for i in np.nonzero(hit)[0][:100]:
        q = o[i] + (s * t[i])[:, None] * d[i]
        assert np.all(q[:, 2] - grid.height(q[:, 0], q[:, 1]) > -1e-6)


def test_heightgrid_clamps_outside_and_gradient_is_exact():
    g = HeightGrid(0.0, 0.0, 1.0, np.array([[0.0, 1.0], [2.0, 3.0]]))
    assert g.height(np.array([0.5]), np.array([0.5]))[0] == pytest.approx(1.5)
    assert g.height(np.array([9.0]), np.array([-9.0]))[0] == pytest.approx(1.0)  # clamped to the edge
    gx, gy = g.gradient(np.array([0.3]), np.array([0.6]))
    assert (gx[0], gy[0]) == pytest.approx((1.0, 2.0))


def _closest_by_scan(candidates, n):
    """The reduction as first written: one pass per primitive, keeping strict improvements."""
    t_best, normal, index = np.full(n, np.inf), np.zeros((n, 3)), np.full(n, -1)
    for k, (t, nrm) in enumerate(candidates):
        better = t < t_best
        t_best = np.where(better, t, t_best)
        normal[better] = nrm[better]
        index[better] = k
    return t_best, normal, index


def test_closest_equals_a_scan_keeping_strict_improvements_ties_to_the_first(rng):
    n = 500
    candidates = []
    for _ in range(6):
        t = np.where(rng.random(n) < 0.4, rng.choice([1.0, 2.0, 3.0], n), np.inf)  # many ties
        candidates.append((t, rng.normal(size=(n, 3))))
    hits = closest(candidates, n)
    t_ref, normal_ref, index_ref = _closest_by_scan(candidates, n)
    assert np.array_equal(hits.t, t_ref) and np.array_equal(hits.index, index_ref)
    assert np.array_equal(hits.normal, normal_ref)


def test_box_slabs_equal_the_axis_reductions_bit_for_bit(rng):
    o = rng.uniform(-3, 3, (2000, 3))
    d = rng.normal(0.0, 0.3, (2000, 3)) - o  # towards the box, mostly
    d[:200, 0] = 0.0  # axis-parallel rays: 0·inf = NaN inside the slab arithmetic
    centre, half, yaw = np.array([0.2, -0.1, 0.3]), np.array([0.8, 0.5, 0.4]), 0.4
    t, _ = ray_box(o, d, centre, half, yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    ol, dl = (o - centre) @ R, d @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dl
        t1, t2 = (-half - ol) * inv, (half - ol) * inv
    near, far = np.fmin(t1, t2).max(axis=1), np.fmax(t1, t2).min(axis=1)
    hit = (near <= far) & (near > 1e-6)
    assert hit.sum() > 100
    assert np.array_equal(np.isfinite(t), hit)
    assert np.array_equal(t[hit], near[hit])
