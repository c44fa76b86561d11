"""Every cost term's analytic gradient against central finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.planning import RobotConfig, costs
from tadreamer.planning.bspline import jerk_matrix
from tadreamer.planning.optimizer import PieceProblem
from tadreamer.types import Mode


def numeric_grad(f, x, h=1e-6):
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        g[i] = (f(xp) - f(xm)) / (2 * h)
    return g


def check(f_and_g, x, rtol=1e-4, atol=1e-6):
    _, g = f_and_g(x)
    num = numeric_grad(lambda y: f_and_g(y)[0], x)
    assert np.allclose(g, num, rtol=rtol, atol=atol), np.abs(g - num).max()
    return g


def test_smoothness(rng):
    Q = rng.normal(size=(9, 3))
    D3 = jerk_matrix(9)
    check(lambda q: costs.smoothness_cost(q, D3, 0.3), Q)


def test_limit_is_active_and_exact(rng):
    X = rng.normal(scale=2.0, size=(20, 3))
    g = check(lambda x: costs.limit_cost(x, 1.5), X)
    assert np.any(g != 0)


@pytest.mark.parametrize("term", ["curvature", "yaw_rate"])
def test_planar_terms(rng, term):
    V = rng.normal(size=(25, 3))
    V[:, :2] += 0.4 * np.sign(V[:, :2])  # away from standstill, where κ² is steep
    A = rng.normal(scale=3.0, size=(25, 3))
    fn = costs.curvature_cost if term == "curvature" else costs.yaw_rate_cost
    c, gV, gA = fn(V, A, 0.8, 0.02)
    assert c > 0
    nV = numeric_grad(lambda v: fn(v, A, 0.8, 0.02)[0], V)
    nA = numeric_grad(lambda a: fn(V, a, 0.8, 0.02)[0], A)
    assert np.allclose(gV, nV, rtol=1e-4, atol=1e-6) and np.allclose(gA, nA, rtol=1e-4, atol=1e-6)


def test_curvature_cost_is_exact_curvature_above_standstill():
    # A circle of radius 0.5 m at 1 m/s: κ = 2, centripetal acceleration 2 m/s².
    V = np.array([[1.0, 0.0, 0.0]])
    A = np.array([[0.0, 2.0, 0.0]])
    assert costs.curvature_cost(V, A, 2.0 * 1.001, 1e-6)[0] == 0.0
    assert costs.curvature_cost(V, A, 1.9, 1e-6)[0] == pytest.approx((4.0 - 1.9**2) ** 2 / 1.9**4, rel=1e-5)


def test_field_terms(wall_map, rng):
    P = np.column_stack([rng.uniform(5.0, 7.0, 15), rng.uniform(1.0, 7.0, 15), rng.uniform(0.3, 2.4, 15)])
    P = wall_map.to_local(P)  # the map's fields are in its local frame
    g3 = check(lambda p: costs.clearance_3d_cost(p, wall_map.esdf, 0.6), P, atol=1e-5)
    assert np.any(g3 != 0)
    check(lambda p: costs.clearance_2d_cost(p, wall_map.band, 0.6), P, atol=1e-5)
    check(lambda p: costs.terrain_cost(p, wall_map.terrain, 0.2), P, atol=1e-5)
    check(lambda p: costs.flight_height_cost(p, wall_map.terrain, 1.5), P, atol=1e-5)
    R = rng.normal(size=P.shape)
    check(lambda p: costs.waypoint_cost(p, R), P)


@pytest.mark.parametrize("mode", [Mode.GROUND, Mode.AIR])
def test_whole_objective_gradient(wall_map, rng, mode):
    n = 12
    line = np.linspace([3.0, 2.0, 0.2], [7.5, 6.0, 1.5 if mode is Mode.AIR else 0.2], n)
    Q = line + rng.normal(scale=0.15, size=(n, 3))
    Q[:3], Q[-3:] = Q[0], Q[-1]
    refs = np.array([[5.0, 4.0, 1.0]])
    robot = RobotConfig()
    problem = PieceProblem(mode, Q, 0.3, refs, np.array([4.5]), wall_map, robot)
    x = problem.initial()
    f, g = problem.objective(x)
    num = numeric_grad(lambda y: problem.objective(y)[0], x, h=1e-6)
    assert f > 0
    assert np.allclose(g, num, rtol=1e-4, atol=1e-4 * max(1.0, np.abs(num).max())), np.abs(g - num).max()
