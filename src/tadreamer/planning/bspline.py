"""Uniform cubic B-splines: basis matrices for evaluation and derivatives, and a curve object.

With control points Q (n, 3) and knot interval Δt, segment j (u ∈ [j, j+1], u = t/Δt) is
``p(u) = [1, s, s², s³] · M · [Q_j, Q_{j+1}, Q_{j+2}, Q_{j+3}]``, s = u − j, with

    M = 1/6 [[ 1,  4,  1, 0],
             [-3,  0,  3, 0],
             [ 3, -6,  3, 0],
             [-1,  3, -3, 1]].

The curve has n − 3 segments and lasts (n − 3)·Δt. Three equal control points at an end pin the
curve there with zero velocity and acceleration (rest-to-rest pieces). Evaluation is a matrix
product ``P = B(u) Q``, so costs at fixed parameters have gradients ``Bᵀ ∂C/∂P``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.sparse import csr_matrix

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray

__all__ = ["UniformBSpline", "basis_matrices", "jerk_matrix"]

_M = (
    np.array([[1.0, 4.0, 1.0, 0.0], [-3.0, 0.0, 3.0, 0.0], [3.0, -6.0, 3.0, 0.0], [-1.0, 3.0, -3.0, 1.0]])
    / 6.0
)


def basis_matrices(n_ctrl: int, u: ArrayLike, sparse: bool = False) -> tuple[Any, Any, Any]:
    """(m, n) matrices giving p, dp/du and d²p/du² at parameters u (m,) ∈ [0, n − 3].

    Divide the derivative rows by Δt and Δt² to get velocity and acceleration. Each row has
    four non-zeros; ``sparse=True`` returns CSR matrices (long pieces: the products stay O(m)).
    """
    if n_ctrl < 4:
        raise ValidationError(f"a cubic B-spline needs at least 4 control points, but got {n_ctrl}")
    uu = np.clip(np.asarray(u, dtype=np.float64).reshape(-1), 0.0, n_ctrl - 3.0)
    j = np.minimum(np.floor(uu).astype(np.int64), n_ctrl - 4)
    s = uu - j
    ones, zeros = np.ones_like(s), np.zeros_like(s)
    powers = (
        np.stack([ones, s, s * s, s**3], axis=1),
        np.stack([zeros, ones, 2 * s, 3 * s * s], axis=1),
        np.stack([zeros, zeros, 2 * ones, 6 * s], axis=1),
    )
    rows = np.arange(len(uu))[:, None]
    cols = j[:, None] + np.arange(4)[None, :]
    mats = []
    for pw in powers:
        if sparse:
            rr = np.broadcast_to(rows, cols.shape).ravel()
            mats.append(csr_matrix(((pw @ _M).ravel(), (rr, cols.ravel())), shape=(len(uu), n_ctrl)))
            continue
        B = np.zeros((len(uu), n_ctrl))
        B[rows, cols] = pw @ _M
        mats.append(B)
    return mats[0], mats[1], mats[2]


def jerk_matrix(n_ctrl: int, sparse: bool = False) -> Any:
    """(n − 3, n) third-difference matrix: rows give d³p/du³ on each segment (constant there)."""
    idx = np.arange(n_ctrl - 3)
    coef = (-1.0, 3.0, -3.0, 1.0)
    if sparse:
        rows = np.repeat(idx, 4)
        cols = (idx[:, None] + np.arange(4)[None, :]).ravel()
        return csr_matrix((np.tile(coef, len(idx)), (rows, cols)), shape=(n_ctrl - 3, n_ctrl))
    D = np.zeros((n_ctrl - 3, n_ctrl))
    for k, c in enumerate(coef):
        D[idx, idx + k] = c
    return D


@dataclass(frozen=True, eq=False)
class UniformBSpline:
    """A uniform cubic B-spline: control points (n, 3) m and knot interval ``interval`` s."""

    control_points: FloatArray
    interval: float

    def __post_init__(self) -> None:
        Q = np.asarray(self.control_points, dtype=np.float64)
        if Q.ndim != 2 or Q.shape[0] < 4:
            raise ValidationError(f"control points must have shape (n >= 4, d), but got {Q.shape}")
        if not self.interval > 0:
            raise ValidationError(f"knot interval must be > 0 s, but got {self.interval}")
        object.__setattr__(self, "control_points", Q)

    @property
    def duration(self) -> float:
        return (len(self.control_points) - 3) * self.interval

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration (m, d) at times t (m,) s in [0, duration] (clamped)."""
        u = np.asarray(t, dtype=np.float64).reshape(-1) / self.interval
        B0, B1, B2 = basis_matrices(len(self.control_points), u, sparse=True)
        Q = self.control_points
        return B0 @ Q, (B1 @ Q) / self.interval, (B2 @ Q) / self.interval**2

    def jerk(self) -> FloatArray:
        """Jerk (n − 3, d) m/s³ on each segment."""
        return jerk_matrix(len(self.control_points)) @ self.control_points / self.interval**3
