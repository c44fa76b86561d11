"""What one ICP step estimates, for fixed pairs: strategy objects sharing one interface.

Each estimator minimises the weighted objective ``Σ w_j ‖R·diag(s)·p_j + t − q_j‖²`` (weights
sum to 1) over its own parameters and never returns a worse transform than the one it starts
from:

- :class:`CoupledScaleEstimator` (stage 1): s = (s_h, κ·s_h, s_v) with κ fixed, R = I, t = 0;
  closed form.
- :class:`AnisotropicSimilarityEstimator` (stage 2): three free scales, R ∈ SO(3), t;
  alternating weighted Kabsch (R, t | s) and per-axis closed form (s, t | R), each an exact
  block minimiser, so the objective cannot increase.
- :class:`IsotropicSimilarityEstimator` (baseline, and stage 2's warm-up): one common scale
  factor on fixed axis ratios, R, t; weighted Umeyama, exact.

Scale bounds are per axis (lower (3,), upper (3,)); the closed forms clip exactly because each
restricted problem is a convex quadratic in the clipped variable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tadreamer.calibration.transform import ScaledTransform
from tadreamer.frames import FloatArray

__all__ = [
    "AnisotropicSimilarityEstimator",
    "CoupledScaleEstimator",
    "Estimator",
    "IsotropicSimilarityEstimator",
    "per_axis_scale_translation",
    "weighted_kabsch",
    "weighted_objective",
    "weighted_umeyama",
]

_TINY = 1e-15


class Estimator(Protocol):
    """Fits a :class:`ScaledTransform` to fixed weighted pairs, starting from ``initial``."""

    name: str

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Per-axis scale bounds (lower (3,), upper (3,)) of the transforms it returns."""
        ...

    def estimate(
        self, source: FloatArray, target: FloatArray, weights: FloatArray, initial: ScaledTransform
    ) -> ScaledTransform: ...


def weighted_objective(
    transform: ScaledTransform, source: FloatArray, target: FloatArray, weights: FloatArray
) -> float:
    """Σ w ‖R·diag(s)·p + t − q‖² (m² when the weights sum to 1)."""
    r = transform.apply(source) - target
    return float(np.sum(weights * np.einsum("ij,ij->i", r, r)))


def weighted_kabsch(
    source: FloatArray, target: FloatArray, weights: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """R ∈ SO(3), t minimising Σ w ‖R·p + t − q‖² (weights > 0, any scale)."""
    W = float(np.sum(weights))
    mu_p = weights @ source / W
    mu_q = weights @ target / W
    H = ((target - mu_q) * weights[:, None]).T @ (source - mu_p)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    return R, mu_q - R @ mu_p


def weighted_umeyama(
    source: FloatArray, target: FloatArray, weights: FloatArray, bounds: tuple[float, float]
) -> tuple[float, FloatArray, FloatArray]:
    """Scale s ∈ bounds, R ∈ SO(3), t minimising Σ w ‖s·R·p + t − q‖² (Umeyama 1991, weighted)."""
    W = float(np.sum(weights))
    mu_p = weights @ source / W
    mu_q = weights @ target / W
    pc = source - mu_p
    H = ((target - mu_q) * weights[:, None]).T @ pc / W
    U, sv, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    D = np.array([1.0, 1.0, d])
    R = U @ np.diag(D) @ Vt
    var_p = float(weights @ np.einsum("ij,ij->i", pc, pc) / W)
    s = float(np.dot(sv, D) / var_p) if var_p > _TINY else 1.0
    s = float(np.clip(s, bounds[0], bounds[1]))
    return s, R, mu_q - s * (R @ mu_p)


def per_axis_scale_translation(
    source: FloatArray,
    target: FloatArray,
    weights: FloatArray,
    rotation: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    current: FloatArray,
    locked: NDArray[np.bool_],
) -> tuple[FloatArray, FloatArray]:
    """Scales s (3,) and t minimising Σ w ‖R·diag(s)·p + t − q‖² for a fixed R.

    With q' = Rᵀq and u = Rᵀt the problem splits into three weighted line fits
    q'_k ≈ s_k·p_k + u_k. Locked axes (and axes whose p_k does not vary) keep ``current``.
    """
    W = float(np.sum(weights))
    q_rot = target @ rotation  # rows are Rᵀ q
    mu_p = weights @ source / W
    mu_q = weights @ q_rot / W
    pc = source - mu_p
    var_p = weights @ (pc * pc) / W
    cov = weights @ (pc * (q_rot - mu_q)) / W
    scale = np.array(current, dtype=np.float64)
    free = (~locked) & (var_p > _TINY * np.maximum(1.0, mu_p**2))
    scale[free] = cov[free] / var_p[free]
    scale = np.clip(scale, lower, upper)
    u = mu_q - scale * mu_p
    return scale, rotation @ u


@dataclass(frozen=True)
class CoupledScaleEstimator:
    """Stage 1: scale only, s = (s_h, κ·s_h, s_v), no rotation or translation.

    For fixed pairs: s_h = Σw(p_x q_x + κ p_y q_y) / Σw(p_x² + κ² p_y²), s_v = Σw p_z q_z / Σw p_z²,
    each clipped to its bounds (exact: the objective is a separable convex quadratic).
    """

    kappa: float
    lower: FloatArray
    upper: FloatArray
    name: str = "kappa-coupled scale"

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return self.lower, self.upper

    def estimate(
        self, source: FloatArray, target: FloatArray, weights: FloatArray, initial: ScaledTransform
    ) -> ScaledTransform:
        k = self.kappa
        px, py, pz = source.T
        qx, qy, qz = target.T
        den_h = float(weights @ (px * px + k * k * py * py))
        den_v = float(weights @ (pz * pz))
        s_h = float(weights @ (px * qx + k * py * qy)) / den_h if den_h > _TINY else initial.scale[0]
        s_v = float(weights @ (pz * qz)) / den_v if den_v > _TINY else initial.scale[2]
        lo_h = max(self.lower[0], self.lower[1] / k)
        hi_h = min(self.upper[0], self.upper[1] / k)
        s_h = float(np.clip(s_h, lo_h, max(lo_h, hi_h)))
        s_v = float(np.clip(s_v, self.lower[2], self.upper[2]))
        return ScaledTransform.from_scale([s_h, k * s_h, s_v])


@dataclass(frozen=True)
class AnisotropicSimilarityEstimator:
    """Stage 2: per-axis scales, rotation and translation by exact block-coordinate descent.

    Alternates (R, t | s) by weighted Kabsch and (s, t | R) by three line fits, starting from
    the current transform, for at most ``inner_iterations`` sweeps or until a sweep improves
    the objective by less than ``inner_tolerance`` (relative). ``locked`` axes keep their scale.
    """

    lower: FloatArray
    upper: FloatArray
    locked: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(3, dtype=bool))
    inner_iterations: int = 100
    inner_tolerance: float = 1e-9
    name: str = "per-axis scale + R, t"

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return self.lower, self.upper

    def estimate(
        self, source: FloatArray, target: FloatArray, weights: FloatArray, initial: ScaledTransform
    ) -> ScaledTransform:
        scale = np.array(initial.scale)
        best = initial
        best_f = weighted_objective(initial, source, target, weights)
        for _ in range(self.inner_iterations):
            R, t = weighted_kabsch(source * scale, target, weights)
            scale, t = per_axis_scale_translation(
                source, target, weights, R, self.lower, self.upper, scale, self.locked
            )
            candidate = ScaledTransform(scale, R, t)
            f = weighted_objective(candidate, source, target, weights)
            improved = best_f - f
            if f <= best_f:
                best, best_f = candidate, f
            if improved <= self.inner_tolerance * max(best_f, _TINY):
                break
        return best


@dataclass(frozen=True)
class IsotropicSimilarityEstimator:
    """One common scale factor c plus R, t (weighted Umeyama): s = c · ``shape``.

    With ``shape`` = (1, 1, 1) this is the isotropic baseline; with shape = S0 it keeps stage 1's
    axis ratios and finds R, t and an overall factor (stage 2's warm-up). ``lower``/``upper``
    bound every axis of s, which bounds c exactly (Umeyama's R does not depend on c > 0).
    """

    lower: float | FloatArray
    upper: float | FloatArray
    shape: FloatArray = field(default_factory=lambda: np.ones(3))
    name: str = "isotropic scale + R, t"

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return bounds_array(self.lower), bounds_array(self.upper)

    def estimate(
        self, source: FloatArray, target: FloatArray, weights: FloatArray, initial: ScaledTransform
    ) -> ScaledTransform:
        shape = np.asarray(self.shape, dtype=np.float64)
        lower, upper = self.bounds
        c_lo, c_hi = float(np.max(lower / shape)), float(np.min(upper / shape))
        c, R, t = weighted_umeyama(source * shape, target, weights, (c_lo, max(c_lo, c_hi)))
        candidate = ScaledTransform(c * shape, R, t)
        if weighted_objective(candidate, source, target, weights) > weighted_objective(
            initial, source, target, weights
        ):
            return initial  # the start may lie outside this family (other axis ratios)
        return candidate


def bounds_array(value: ArrayLike) -> FloatArray:
    """A per-axis bound (3,) from a scalar or a 3-vector."""
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()
