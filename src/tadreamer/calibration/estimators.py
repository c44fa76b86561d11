"""What one ICP step estimates, for fixed pairs: strategy objects sharing one interface.

Each estimator minimises the weighted objective ``Σ w_j ‖R·diag(s)·p_j + t − q_j‖²`` (weights
sum to about 1: one half per direction, times the range weights, see ``correspondences``)
plus its :class:`PosePrior` penalty over its own parameters and never returns a worse
transform than the one it starts from:

- :class:`CoupledScaleEstimator` (stage 1): s = (s_h, κ·s_h, s_v) with κ fixed, R = I, t = 0;
  closed form.
- :class:`AnisotropicSimilarityEstimator` (stage 2): three free scales, R ∈ SO(3), t;
  alternating weighted Kabsch (R, t | s) and per-axis closed form (s, t | R), each an exact
  block minimiser, so the objective cannot increase.
- :class:`IsotropicSimilarityEstimator` (baseline, and stage 2's warm-up): one common scale
  factor on fixed axis ratios, R, t; weighted Umeyama, exact.
- :class:`GaussNewtonEstimator` (stage 2's refinement with ``stage2.refiner = "gauss-newton"``;
  the default is the block estimator above): three free scales, R, t by damped
  Gauss–Newton (Levenberg–Marquardt) on the point-to-point term plus the range-along-the-ray
  term the pairs may carry (``planes``: measured normals and weights, see ``correspondences``);
  a step is kept only when it lowers the objective by more than rounding could.

Scale bounds are per axis (lower (3,), upper (3,)); the closed forms clip exactly because each
restricted problem is a convex quadratic in the clipped variable.

The pose prior says what the paper states: the first imagined and measured frames share the
camera, so R ≈ I and t ≈ 0. It adds ``λ_t·‖t‖² + λ_R·(3 − tr R)`` (m²; ``3 − tr R`` = ½‖R − I‖²_F =
2(1 − cos θ)). Both terms keep every block closed form: t's normal equations gain ``λ_t``, and
the rotation block stays an orthogonal Procrustes problem on a shifted cross-covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray
from tadreamer.scaled_transform import ScaledTransform

__all__ = [
    "AnisotropicSimilarityEstimator",
    "CoupledScaleEstimator",
    "Estimator",
    "GaussNewtonEstimator",
    "IsotropicSimilarityEstimator",
    "PosePrior",
    "per_axis_scale_translation",
    "weighted_kabsch",
    "weighted_objective",
    "weighted_umeyama",
]

_TINY = 1e-15
#: Sweeps of the (c | R), (R | c) blocks in the isotropic estimator when a rotation prior couples them.
_ISOTROPIC_SWEEPS = 20


@dataclass(frozen=True)
class PosePrior:
    """Soft prior centred on the identity pose: ``translation·‖t‖² + rotation·(3 − tr R)`` (m²).

    ``translation`` is dimensionless (the data term's weights sum to about 1, so a weight λ makes a
    shift of the first camera by d metres cost as much as moving every pair by √λ·d);
    ``rotation`` is in m²: (3 − tr R)·ℓ² is the squared chord a turn by θ moves a point at
    distance ℓ from the axis, so ``rotation = λ·ℓ²`` treats turns like shifts at range ℓ.
    """

    translation: float = 0.0
    rotation: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(w) and w >= 0 for w in (self.translation, self.rotation)):
            raise ValidationError(
                f"pose prior weights must be finite and >= 0, but got {self.translation}, {self.rotation}"
            )

    @classmethod
    def at_range(cls, weight: float, length: float) -> PosePrior:
        """Weight λ on the camera shift and on the chord of a point at ``length`` m."""
        return cls(float(weight), float(weight) * float(length) ** 2)

    @property
    def active(self) -> bool:
        return self.translation > 0 or self.rotation > 0

    def penalty(self, transform: ScaledTransform) -> float:
        t = transform.translation
        return self.translation * float(t @ t) + self.rotation * (3.0 - float(np.trace(transform.rotation)))

    def ridge(self, W: float) -> tuple[float, float]:
        """(W·λ_t/(W + λ_t), W/(W + λ_t)): the weight of the mean offset and the shrink of the
        translation that eliminating t in closed form leaves."""
        return W * self.translation / (W + self.translation), W / (W + self.translation)


NO_PRIOR = PosePrior()


#: The range term of fixed pairs: measured normals (M, 3) and the term's weights (M,).
Planes = tuple[FloatArray, FloatArray]


class Estimator(Protocol):
    """Fits a :class:`ScaledTransform` to fixed weighted pairs, starting from ``initial``.

    ``planes``: the pairs' range term, when they carry one; an estimator that does not model it
    ignores it (the ICP loop only adds it to runs whose estimator does)."""

    @property
    def name(self) -> str:
        """What the estimator fits, for the calibration record (read-only: estimators are frozen)."""
        ...

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Per-axis scale bounds (lower (3,), upper (3,)) of the transforms it returns."""
        ...

    def penalty(self, transform: ScaledTransform) -> float:
        """Prior term (m²) the estimator adds to the data objective at ``transform``."""
        ...

    def estimate(
        self,
        source: FloatArray,
        target: FloatArray,
        weights: FloatArray,
        initial: ScaledTransform,
        planes: Planes | None = None,
    ) -> ScaledTransform: ...


def weighted_objective(
    transform: ScaledTransform, source: FloatArray, target: FloatArray, weights: FloatArray
) -> float:
    """Σ w ‖R·diag(s)·p + t − q‖² (m² when the weights sum to 1)."""
    r = transform.apply(source) - target
    return float(np.sum(weights * np.einsum("ij,ij->i", r, r)))


def weighted_kabsch(
    source: FloatArray, target: FloatArray, weights: FloatArray, prior: PosePrior = NO_PRIOR
) -> tuple[FloatArray, FloatArray]:
    """R ∈ SO(3), t minimising Σ w ‖R·p + t − q‖² + prior (weights > 0, any scale).

    Eliminating t = W·(μ_q − R·μ_p)/(W + λ_t) leaves max tr(Rᵀ·M) with
    M = H + c·μ_q·μ_pᵀ + (λ_R/2)·I, c = W·λ_t/(W + λ_t): an orthogonal Procrustes problem.
    """
    W = float(np.sum(weights))
    mu_p = weights @ source / W
    mu_q = weights @ target / W
    M = ((target - mu_q) * weights[:, None]).T @ (source - mu_p)
    offset, shrink = prior.ridge(W)
    if prior.active:
        M = M + offset * np.outer(mu_q, mu_p) + 0.5 * prior.rotation * np.eye(3)
    R = _nearest_rotation(M)
    return R, shrink * (mu_q - R @ mu_p)


def _nearest_rotation(M: FloatArray) -> FloatArray:
    """argmax over R ∈ SO(3) of tr(Rᵀ·M)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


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
    translation_prior: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Scales s (3,) and t minimising Σ w ‖R·diag(s)·p + t − q‖² + λ_t·‖t‖² for a fixed R.

    With q' = Rᵀq and u = Rᵀt (‖u‖ = ‖t‖) the problem splits into three weighted line fits
    q'_k ≈ s_k·p_k + u_k with a ridge λ_t on u_k: u_k(s) = W·(μ_q − s·μ_p)/(W + λ_t), and the
    profile in s_k is a convex quadratic (so clipping s_k is exact). Locked axes (and axes the
    data cannot resolve) keep ``current``.
    """
    W = float(np.sum(weights))
    q_rot = target @ rotation  # rows are Rᵀ q
    mu_p = weights @ source / W
    mu_q = weights @ q_rot / W
    pc = source - mu_p
    var_p = weights @ (pc * pc) / W
    cov = weights @ (pc * (q_rot - mu_q)) / W
    # with the ridge: s = (cov + ρ·μ_p·μ_q) / (var + ρ·μ_p²), ρ = λ_t / (W + λ_t) (1 for t = 0)
    offset, shrink = PosePrior(translation_prior).ridge(W)
    rho = offset / W
    num = cov + rho * mu_p * mu_q
    den = var_p + rho * mu_p**2
    scale = np.array(current, dtype=np.float64)
    free = (~locked) & (den > _TINY * np.maximum(1.0, mu_p**2))
    scale[free] = num[free] / den[free]
    scale = np.clip(scale, lower, upper)
    u = shrink * (mu_q - scale * mu_p)
    return scale, rotation @ u


@dataclass(frozen=True)
class CoupledScaleEstimator:
    """Stage 1: scale only, s = (s_h, κ·s_h, s_v), no translation and a fixed ``rotation`` (I
    unless the clouds' ground planes say the imagined one is tilted; see :mod:`.levelling`).

    For fixed pairs, with q' = Rᵀq: s_h = Σw(p_x q'_x + κ p_y q'_y) / Σw(p_x² + κ² p_y²),
    s_v = Σw p_z q'_z / Σw p_z², each clipped to its bounds (exact: the objective is a separable
    convex quadratic).
    """

    kappa: float
    lower: FloatArray
    upper: FloatArray
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    name: str = "kappa-coupled scale"

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return self.lower, self.upper

    def penalty(self, transform: ScaledTransform) -> float:
        return 0.0  # R and t are fixed by construction

    def estimate(
        self,
        source: FloatArray,
        target: FloatArray,
        weights: FloatArray,
        initial: ScaledTransform,
        planes: Planes | None = None,
    ) -> ScaledTransform:
        k = self.kappa
        px, py, pz = source.T
        qx, qy, qz = (target @ self.rotation).T  # rows are Rᵀ q
        den_h = float(weights @ (px * px + k * k * py * py))
        den_v = float(weights @ (pz * pz))
        s_h = float(weights @ (px * qx + k * py * qy)) / den_h if den_h > _TINY else initial.scale[0]
        s_v = float(weights @ (pz * qz)) / den_v if den_v > _TINY else initial.scale[2]
        lo_h = max(self.lower[0], self.lower[1] / k)
        hi_h = min(self.upper[0], self.upper[1] / k)
        s_h = float(np.clip(s_h, lo_h, max(lo_h, hi_h)))
        s_v = float(np.clip(s_v, self.lower[2], self.upper[2]))
        return ScaledTransform([s_h, k * s_h, s_v], self.rotation, np.zeros(3))


@dataclass(frozen=True)
class AnisotropicSimilarityEstimator:
    """Stage 2: per-axis scales, rotation and translation by exact block-coordinate descent.

    Alternates (R, t | s) by weighted Kabsch and (s, t | R) by three line fits, starting from
    the current transform, for at most ``inner_iterations`` sweeps or until a sweep improves
    the objective (data + ``prior``) by less than ``inner_tolerance`` (relative). ``locked``
    axes keep their scale.
    """

    lower: FloatArray
    upper: FloatArray
    locked: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(3, dtype=bool))
    inner_iterations: int = 100
    inner_tolerance: float = 1e-9
    prior: PosePrior = NO_PRIOR
    name: str = "per-axis scale + R, t"

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return self.lower, self.upper

    def penalty(self, transform: ScaledTransform) -> float:
        return self.prior.penalty(transform)

    def estimate(
        self,
        source: FloatArray,
        target: FloatArray,
        weights: FloatArray,
        initial: ScaledTransform,
        planes: Planes | None = None,
    ) -> ScaledTransform:
        scale = np.array(initial.scale)
        best = initial
        best_f = weighted_objective(initial, source, target, weights) + self.penalty(initial)
        for _ in range(self.inner_iterations):
            R, t = weighted_kabsch(source * scale, target, weights, self.prior)
            scale, t = per_axis_scale_translation(
                source, target, weights, R, self.lower, self.upper, scale, self.locked, self.prior.translation
            )
            candidate = ScaledTransform(scale, R, t)
            f = weighted_objective(candidate, source, target, weights) + self.penalty(candidate)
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
    With a ``prior``, t is eliminated in closed form and (c | R), (R | c) alternate, each
    exact, so the objective still cannot increase.
    """

    lower: float | FloatArray
    upper: float | FloatArray
    shape: FloatArray = field(default_factory=lambda: np.ones(3))
    prior: PosePrior = NO_PRIOR
    name: str = "isotropic scale + R, t"

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return bounds_array(self.lower), bounds_array(self.upper)

    def penalty(self, transform: ScaledTransform) -> float:
        return self.prior.penalty(transform)

    def estimate(
        self,
        source: FloatArray,
        target: FloatArray,
        weights: FloatArray,
        initial: ScaledTransform,
        planes: Planes | None = None,
    ) -> ScaledTransform:
        shape = np.asarray(self.shape, dtype=np.float64)
        lower, upper = self.bounds
        c_lo, c_hi = float(np.max(lower / shape)), float(np.min(upper / shape))
        if self.prior.active:
            candidate = _similarity_with_prior(
                source * shape, target, weights, (c_lo, max(c_lo, c_hi)), self.prior, shape
            )
        else:
            c, R, t = weighted_umeyama(source * shape, target, weights, (c_lo, max(c_lo, c_hi)))
            candidate = ScaledTransform(c * shape, R, t)
        f_candidate = weighted_objective(candidate, source, target, weights) + self.penalty(candidate)
        if f_candidate > weighted_objective(initial, source, target, weights) + self.penalty(initial):
            return initial  # the start may lie outside this family (other axis ratios)
        return candidate


@dataclass(frozen=True)
class GaussNewtonEstimator:
    """Stage 2's optional refinement (``stage2.refiner``): per-axis scales, R and t by
    Levenberg–Marquardt.

    Minimises ``Σ w‖m − q‖² + Σ v·(n·(m − q))² + prior`` over (log s, rotation vector, t) with
    m = R·diag(s)·p + t; the second sum is the range term of ``planes`` (normals n, weights v),
    absent when None. Each iteration solves the damped normal equations (H + μ·diag H)·δ = −g
    and keeps the step only when it lowers the objective by more than ``min_decrease`` (relative):
    so a step the last bits of the input could decide is never taken, and the objective cannot
    increase. At most ``iterations`` solves; ``locked`` axes keep their scale; scales are clipped
    to ``lower``/``upper`` (the step is then re-scored as clipped).
    """

    lower: FloatArray
    upper: FloatArray
    locked: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(3, dtype=bool))
    iterations: int = 12
    min_decrease: float = 1e-10
    prior: PosePrior = NO_PRIOR
    name: str = "per-axis scale + R, t (Gauss-Newton, with the range term)"

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return self.lower, self.upper

    def penalty(self, transform: ScaledTransform) -> float:
        return self.prior.penalty(transform)

    def objective(
        self,
        transform: ScaledTransform,
        source: FloatArray,
        target: FloatArray,
        weights: FloatArray,
        planes: Planes | None,
    ) -> float:
        f = weighted_objective(transform, source, target, weights)
        if planes is not None:
            normals, v = planes
            r = transform.apply(source) - target
            f += float(np.sum(v * np.einsum("ij,ij->i", normals, r) ** 2))
        return f + self.penalty(transform)

    def estimate(
        self,
        source: FloatArray,
        target: FloatArray,
        weights: FloatArray,
        initial: ScaledTransform,
        planes: Planes | None = None,
    ) -> ScaledTransform:
        free = np.concatenate([~np.asarray(self.locked, dtype=bool), np.ones(6, dtype=bool)])
        log_lo, log_hi = np.log(self.lower), np.log(self.upper)
        current = initial
        f = self.objective(current, source, target, weights, planes)
        mu = 1e-4
        for _ in range(self.iterations):
            H, g = self._normal_equations(current, source, target, weights, planes)
            Hf, gf = H[np.ix_(free, free)], g[free]
            improved = False
            while mu < 1e8:
                damped = Hf + mu * np.diag(np.maximum(np.diag(Hf), 1e-12 * max(np.trace(Hf), 1e-300)))
                try:
                    step = np.linalg.solve(damped, -gf)
                except np.linalg.LinAlgError:
                    mu *= 10.0
                    continue
                delta = np.zeros(9)
                delta[free] = step
                candidate = _stepped(current, delta, log_lo, log_hi)
                f_new = self.objective(candidate, source, target, weights, planes)
                if f_new < f * (1.0 - self.min_decrease):
                    current, f, mu, improved = candidate, f_new, max(mu / 3.0, 1e-9), True
                    break
                mu *= 4.0
            if not improved:
                break
        return current

    def _normal_equations(
        self,
        transform: ScaledTransform,
        source: FloatArray,
        target: FloatArray,
        weights: FloatArray,
        planes: Planes | None,
    ) -> tuple[FloatArray, FloatArray]:
        """Gauss–Newton H (9, 9) and g (9,) in (log s, left rotation vector, t), halved."""
        R, s, t = transform.rotation, transform.scale, transform.translation
        scaled = source * s
        turned = scaled @ R.T  # R·S·p
        r = turned + t - target
        n = len(source)
        J = np.empty((n, 3, 9))
        J[:, :, :3] = scaled[:, None, :] * R[None, :, :]  # ∂m/∂log s_k = s_k·p_k·R e_k
        x, y, z = turned.T
        zero = np.zeros(n)
        rows = [np.stack([zero, z, -y], axis=1), np.stack([-z, zero, x], axis=1)]
        J[:, :, 3:6] = np.stack([*rows, np.stack([y, -x, zero], axis=1)], axis=1)  # ∂m/∂ω = −[R·S·p]×
        J[:, :, 6:] = np.eye(3)
        H = np.einsum("n,nij,nik->jk", weights, J, J)
        g = np.einsum("n,nij,ni->j", weights, J, r)
        if planes is not None:
            normals, v = planes
            Jn = np.einsum("ni,nij->nj", normals, J)
            rn = np.einsum("ni,ni->n", normals, r)
            H += np.einsum("n,nj,nk->jk", v, Jn, Jn)
            g += np.einsum("n,nj,n->j", v, Jn, rn)
        if self.prior.translation > 0:
            H[6:, 6:] += self.prior.translation * np.eye(3)
            g[6:] += self.prior.translation * t
        if self.prior.rotation > 0:
            H[3:6, 3:6] += self.prior.rotation * np.eye(3)
            vee = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
            g[3:6] += 0.5 * self.prior.rotation * vee
        return H, g


def _stepped(
    transform: ScaledTransform, delta: FloatArray, log_lo: FloatArray, log_hi: FloatArray
) -> ScaledTransform:
    """``transform`` moved by ``delta`` = (Δlog s, rotation vector applied on the left, Δt)."""
    scale = np.exp(np.clip(np.log(transform.scale) + delta[:3], log_lo, log_hi))
    rotation = _rotation_vector(delta[3:6]) @ transform.rotation
    return ScaledTransform(scale, rotation, transform.translation + delta[6:])


def _rotation_vector(w: FloatArray) -> FloatArray:
    """exp([w]×) by Rodrigues' formula."""
    theta = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + K
    a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta**2
    return np.eye(3) + a * K + b * (K @ K)


def _similarity_with_prior(
    source: FloatArray,
    target: FloatArray,
    weights: FloatArray,
    bounds: tuple[float, float],
    prior: PosePrior,
    shape: FloatArray,
) -> ScaledTransform:
    """min over c, R, t of Σ w ‖c·R·a + t − q‖² + prior (a = ``source``, already shaped).

    With t(c, R) = W·(μ_q − c·R·μ_a)/(W + λ_t) the objective is
    c²·V − 2c·tr(Rᵀ·H') + λ_R·(3 − tr R) + const (V, H' include the ridge's c·μ terms): for fixed
    c, R = Procrustes(c·H' + λ_R/2·I); for fixed R, c = tr(Rᵀ·H')/V clipped to ``bounds``.
    """
    W = float(np.sum(weights))
    mu_a = weights @ source / W
    mu_q = weights @ target / W
    ac = source - mu_a
    ridge, shrink = prior.ridge(W)
    H = ((target - mu_q) * weights[:, None]).T @ ac + ridge * np.outer(mu_q, mu_a)
    V = float(weights @ np.einsum("ij,ij->i", ac, ac)) + ridge * float(mu_a @ mu_a)
    R = _nearest_rotation(H)
    c = 1.0
    for _ in range(_ISOTROPIC_SWEEPS):
        c_new = float(np.clip(np.trace(R.T @ H) / V, *bounds)) if V > _TINY else 1.0
        R_new = _nearest_rotation(c_new * H + 0.5 * prior.rotation * np.eye(3))
        done = abs(c_new - c) <= 1e-12 * c_new and np.allclose(R_new, R, atol=1e-13)
        c, R = c_new, R_new
        if done:
            break
    t = shrink * (mu_q - c * (R @ mu_a))
    return ScaledTransform(c * shape, R, t)


def bounds_array(value: ArrayLike) -> FloatArray:
    """A per-axis bound (3,) from a scalar or a 3-vector."""
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()
