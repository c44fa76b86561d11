from __future__ import annotations

import numpy as np
import pytest

from tadreamer.planning.bspline import UniformBSpline, basis_matrices, jerk_matrix


def test_basis_is_partition_of_unity_and_derivatives_match_finite_differences(rng):
    n = 9
    u = rng.uniform(0.05, n - 3.05, 40)
    B0, B1, B2 = basis_matrices(n, u)
    assert np.allclose(B0.sum(axis=1), 1.0)
    h = 1e-6
    Bp, _, _ = basis_matrices(n, u + h)
    Bm, _, _ = basis_matrices(n, u - h)
    assert np.allclose((Bp - Bm) / (2 * h), B1, atol=1e-6)
    _, B1p, _ = basis_matrices(n, u + h)
    _, B1m, _ = basis_matrices(n, u - h)
    assert np.allclose((B1p - B1m) / (2 * h), B2, atol=1e-5)


def test_triple_end_points_give_rest_and_jerk_is_third_difference(rng):
    Q = rng.normal(size=(8, 3))
    Q[:3] = Q[0]
    Q[-3:] = Q[-1]
    s = UniformBSpline(Q, 0.4)
    P, V, A = s.evaluate([0.0, s.duration])
    assert np.allclose(P, [Q[0], Q[-1]]) and np.allclose(V, 0) and np.allclose(A, 0)
    t = np.array([0.5, 0.7]) * 0.4 + 0.4  # inside segment 1
    _, _, A2 = s.evaluate(t)
    jerk = (A2[1] - A2[0]) / (t[1] - t[0])
    assert np.allclose(jerk, s.jerk()[1])
    assert jerk_matrix(8).shape == (5, 8)


def test_too_few_control_points():
    with pytest.raises(ValueError, match="n >= 4"):
        UniformBSpline(np.zeros((3, 3)), 0.1)
