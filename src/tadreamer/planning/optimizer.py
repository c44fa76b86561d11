"""Preconditioned L-BFGS over the free control points of one mode-tagged B-spline piece.

The first and last three control points are fixed (rest at the piece's ends); the others move.
Costs are evaluated at fixed parameters, so every term is a matrix product (sparse for long
pieces) plus a pointwise function and the objective's gradient is exact. The solve runs in
variables scaled by the Cholesky factor of the quadratic terms' Hessian (see
:func:`optimize_piece`). BLAS runs single-threaded (the planner wraps the solve in
``threadpoolctl.threadpool_limits(1)``): for these small products threading only adds overhead.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import cholesky_banded, solveh_banded
from scipy.linalg.lapack import dtbtrs
from scipy.sparse import csr_matrix, vstack

from tadreamer.frames import FloatArray
from tadreamer.planning import costs
from tadreamer.planning.bspline import basis_matrices, jerk_matrix
from tadreamer.planning.clearance import safe_clearance
from tadreamer.planning.config import RobotConfig, StoppingCriteria
from tadreamer.planning.mapping import PlanningMap
from tadreamer.types import Mode

__all__ = ["OptimizationResult", "PieceProblem", "optimize_piece"]

Callback = Callable[[int, float], None]

#: Pieces with more control points than this use sparse basis matrices (4 non-zeros per row).
SPARSE_ABOVE = 150


@dataclass(frozen=True, eq=False)
class PieceProblem:
    """The cost of one piece as a function of its free control points.

    ``control_points`` (n, 3) initial guess (rows 0–2 and n−3…n−1 are fixed); ``interval`` Δt s;
    ``ref_params`` (K,) knot-unit parameters of the soft waypoint references ``references`` (K, 3).
    """

    mode: Mode
    control_points: FloatArray
    interval: float
    references: FloatArray
    ref_params: FloatArray
    world: PlanningMap
    robot: RobotConfig
    samples_per_knot: int = 3
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        n = len(self.control_points)
        m = max(2, self.samples_per_knot * (n - 3) + 1)
        u = np.linspace(0.0, n - 3.0, m)
        sparse = n > SPARSE_ABOVE
        B0, B1, B2 = basis_matrices(n, u, sparse=sparse)
        W, _, _ = basis_matrices(n, self.ref_params, sparse=sparse) if len(self.ref_params) else (None,) * 3
        T = (lambda M: M.T.tocsr()) if sparse else (lambda M: np.ascontiguousarray(M.T))
        self._cache.update(
            B0=B0, B1=B1, B2=B2, W=W, D3=jerk_matrix(n, sparse=sparse), B0T=T(B0), B1T=T(B1), B2T=T(B2)
        )
        # the fused objective: P, V, A in one sparse product, and back in one
        dt = self.interval
        Bs, _, _ = basis_matrices(n, u, sparse=True)
        _, B1s, B2s = basis_matrices(n, u, sparse=True)
        stacked = vstack([Bs, B1s / dt, B2s / dt**2]).tocsr()
        D3s = jerk_matrix(n, sparse=True)
        self._cache.update(
            m=m, B=stacked, BT=stacked.T.tocsr(), Hs=((D3s.T @ D3s) / dt**5).tocsr(),
            Ws=None if W is None else basis_matrices(n, self.ref_params, sparse=True)[0],
        )  # fmt: skip

    @property
    def dims(self) -> list[int]:
        """Coordinates L-BFGS moves: x, y on the ground (z follows the terrain, see
        :func:`fit_terrain_height`), x, y, z in the air."""
        return [0, 1] if self.mode is Mode.GROUND else [0, 1, 2]

    @property
    def n_free(self) -> int:
        return max(len(self.control_points) - 6, 0)

    def initial(self) -> FloatArray:
        return self.control_points[3 : len(self.control_points) - 3][:, self.dims].reshape(-1)

    def full(self, x: FloatArray) -> FloatArray:
        Q = self.control_points.copy()
        Q[3 : len(Q) - 3, self.dims] = x.reshape(-1, len(self.dims))
        return Q

    def terms(self, Q: FloatArray) -> dict[str, tuple[float, FloatArray]]:
        """Each weighted term's cost and gradient with respect to all control points (n, 3)."""
        c = self._cache
        dt = self.interval
        wts = self.robot.planner.weights
        P = c["B0"] @ Q
        V = c["B1"] @ Q / dt
        A = c["B2"] @ Q / dt**2
        ground = self.mode is Mode.GROUND
        lim = self.robot.ground if ground else self.robot.air
        safe = safe_clearance(self.robot, self.mode)
        out: dict[str, tuple[float, FloatArray]] = {}

        def add(name: str, weight: float, cost: float, gP=None, gV=None, gA=None) -> None:
            g = np.zeros_like(Q)
            if gP is not None:
                g += c["B0T"] @ gP
            if gV is not None:
                g += c["B1T"] @ gV / dt
            if gA is not None:
                g += c["B2T"] @ gA / dt**2
            out[name] = (weight * cost, weight * g)

        js, jg = costs.smoothness_cost(Q, c["D3"], dt)
        out["smoothness"] = (wts.smoothness * js, wts.smoothness * jg)
        out["velocity"] = _chain(c["B1T"], costs.limit_cost(V, lim.max_speed), wts.velocity, 1 / dt)
        out["acceleration"] = _chain(
            c["B2T"], costs.limit_cost(A, lim.max_acceleration), wts.acceleration, 1 / dt**2
        )
        if len(self.references):
            wc, wg = costs.waypoint_cost(c["W"] @ Q, self.references)
            out["waypoint"] = (wts.waypoint * wc, wts.waypoint * (c["W"].T @ wg))
        eps = 0.25 * self.robot.planner.moving_speed
        if ground:
            out["clearance"] = _chain(
                c["B0T"], costs.clearance_2d_cost(P, self.world.band, safe), wts.clearance
            )
            opts = self.robot.planner
            kappa_max = self.robot.ground.max_curvature * opts.curvature_margin
            kc, kv, ka = costs.curvature_cost(V, A, kappa_max, eps)
            add("curvature", wts.curvature, kc, gV=kv, gA=ka)
            rate_max = self.robot.ground.max_yaw_rate * opts.yaw_rate_margin
            yc, yv, ya = costs.yaw_rate_cost(V, A, rate_max, eps)
            add("yaw_rate", wts.yaw_rate, yc, gV=yv, gA=ya)
        else:
            out["clearance"] = _chain(
                c["B0T"], costs.clearance_3d_cost(P, self.world.esdf, safe), wts.clearance
            )
            out["flight_height"] = _chain(
                c["B0T"],
                costs.flight_height_cost(P, self.world.terrain, self.robot.air.min_flight_height),
                wts.flight_height,
            )
        return out

    def quadratic_hessian(self) -> Any:
        """Per-coordinate Hessian (n_free, n_free) of the quadratic terms (smoothness, waypoints),
        sparse, bandwidth 3: the optimiser's preconditioner."""
        c = self._cache
        n = len(self.control_points)
        wts = self.robot.planner.weights
        D3 = c["D3"][:, 3 : n - 3]
        D3 = D3 if hasattr(D3, "tocsr") else csr_matrix(D3)
        H = (2.0 * wts.smoothness / self.interval**5) * (D3.T @ D3)
        if c["W"] is not None:
            W = c["W"][:, 3 : n - 3]
            W = W if hasattr(W, "tocsr") else csr_matrix(W)
            H = H + (2.0 * wts.waypoint) * (W.T @ W)
        return H.tocsr()

    def objective(self, x: FloatArray) -> tuple[float, FloatArray]:
        """Total cost and its gradient with respect to the free control points (flattened):
        the sum of :meth:`terms`, computed in one pass (two sparse products for all samples)."""
        Q = self.full(x)
        f, G = self.total(Q)
        return f, np.ascontiguousarray(G[3 : len(G) - 3][:, self.dims]).reshape(-1)

    def total(self, Q: FloatArray) -> tuple[float, FloatArray]:
        """Σ of :meth:`terms`' costs and their gradient (n, 3), fused."""
        c = self._cache
        m = c["m"]
        wts = self.robot.planner.weights
        S = c["B"] @ Q
        P, V, A = S[:m], S[m : 2 * m], S[2 * m :]
        ground = self.mode is Mode.GROUND
        lim = self.robot.ground if ground else self.robot.air
        safe = safe_clearance(self.robot, self.mode)
        gS = np.empty_like(S)
        gP, gV, gA = gS[:m], gS[m : 2 * m], gS[2 * m :]
        HQ = c["Hs"] @ Q  # smoothness: ∫|jerk|² dt = Σ Qᵀ (D3ᵀD3 / Δt⁵) Q per coordinate
        f = wts.smoothness * float(np.sum(Q * HQ))
        G = (2.0 * wts.smoothness) * HQ
        fv, gv = costs.limit_cost(V, lim.max_speed)
        fa, ga = costs.limit_cost(A, lim.max_acceleration)
        f += wts.velocity * fv + wts.acceleration * fa
        np.multiply(wts.velocity, gv, out=gV)
        np.multiply(wts.acceleration, ga, out=gA)
        if ground:
            fc, gc = costs.clearance_2d_cost(P, self.world.band, safe)
            np.multiply(wts.clearance, gc, out=gP)
            f += wts.clearance * fc
            opts = self.robot.planner
            eps = 0.25 * opts.moving_speed
            kappa_max = self.robot.ground.max_curvature * opts.curvature_margin
            rate_max = self.robot.ground.max_yaw_rate * opts.yaw_rate_margin
            kc, kv, ka = costs.curvature_cost(V, A, kappa_max, eps)
            yc, yv, ya = costs.yaw_rate_cost(V, A, rate_max, eps)
            f += wts.curvature * kc + wts.yaw_rate * yc
            gV += wts.curvature * kv + wts.yaw_rate * yv
            gA += wts.curvature * ka + wts.yaw_rate * ya
        else:
            fc, gc = costs.clearance_3d_cost(P, self.world.esdf, safe)
            fh, gh = costs.flight_height_cost(P, self.world.terrain, self.robot.air.min_flight_height)
            f += wts.clearance * fc + wts.flight_height * fh
            np.multiply(wts.clearance, gc, out=gP)
            gP += wts.flight_height * gh
        G += c["BT"] @ gS
        if c["Ws"] is not None:
            wc, wg = costs.waypoint_cost(c["Ws"] @ Q, self.references)
            f += wts.waypoint * wc
            G += wts.waypoint * (c["Ws"].T @ wg)
        return float(f), G


def _chain(
    BT: Any, term: tuple[float, FloatArray], weight: float, scale: float = 1.0
) -> tuple[float, FloatArray]:
    cost, grad = term
    return weight * cost, (weight * scale) * (BT @ grad)


@dataclass(frozen=True)
class OptimizationResult:
    """Optimised control points (n, 3), final cost, iterations, whether the gradient tolerance
    (or a step below the :data:`SNAP_M` grid) was reached, and why it stopped."""

    control_points: FloatArray
    cost: float
    iterations: int
    converged: bool
    message: str


#: The most a control point moves in one L-BFGS step, in map cells: the line search never
#: probes a curve far from the last one (where the penalties are meaningless and huge).
MAX_STEP_CELLS = 4.0
#: Every iterate lies on a grid of this step (m, a power of two, so snapping is exact): two
#: runs whose arithmetic differs in the last bits (another BLAS kernel, numpy's SIMD paths, a
#: map built on another CPU) round to the same iterate, so the differences cannot grow from one
#: iteration to the next into another path (they did: the ISPRS UTM plan lasted 182-205 s).
SNAP_M = 2.0**-12
#: Armijo's sufficient-decrease constant and the most step halvings per line search.
ARMIJO = 1e-4
MAX_BACKTRACKS = 40


def optimize_piece(
    problem: PieceProblem,
    stopping: StoppingCriteria | None = None,
    callback: Callback | None = None,
    precondition: bool = True,
) -> OptimizationResult:
    """Minimise the piece's cost with L-BFGS from its initial control points.

    Preconditioned: L-BFGS runs on y with x = x₀ + U⁻¹ y, where UᵀU is the exact Hessian of the
    quadratic terms (jerk, waypoints; banded Cholesky). The jerk term alone has a condition
    number growing like n⁶ (its slow, low-frequency modes are what made plain L-BFGS stop
    unconverged); in y it is the identity, so the iterations go to the constraint terms.

    The iteration is this module's own (:func:`_lbfgs`): a step never moves a control point by
    more than :data:`MAX_STEP_CELLS` map cells, the line search is Armijo backtracking, and the
    solve stops at the projected-gradient tolerance (or the iteration limit), not at a small
    relative cost decrease: each decision compares well-separated numbers, so last-bit
    differences of the BLAS or SIMD kernels do not pick another path (issue 23).
    ``stopping.relative_cost_tolerance`` is not used.
    """
    stop = stopping or problem.robot.planner.stopping
    if problem.n_free == 0:
        f, _ = problem.objective(np.zeros(0))
        return OptimizationResult(problem.control_points.copy(), f, 0, True, "no free control points")
    x0 = problem.initial()
    d = len(problem.dims)
    step_x, grad_y = _identity_map, _identity_map
    if precondition and problem.n_free > 1:
        step_x, grad_y = _cholesky_maps(problem.quadratic_hessian(), d)
    cap = MAX_STEP_CELLS * problem.world.terrain.grid.resolution
    x, f, it, converged, message = _lbfgs(problem.objective, x0, step_x, grad_y, stop, cap, callback)
    Q = problem.full(x)
    if problem.mode is Mode.GROUND:
        Q = fit_terrain_height(Q, problem.interval, problem.world, problem.robot)
    return OptimizationResult(Q, f, it, converged, message)


def _lbfgs(
    fun: Callable[[FloatArray], tuple[float, FloatArray]],
    x0: FloatArray,
    step_x: Callable[[FloatArray], FloatArray],
    grad_y: Callable[[FloatArray], FloatArray],
    stop: StoppingCriteria,
    cap: float,
    callback: Callback | None,
) -> tuple[FloatArray, float, int, bool, str]:
    """L-BFGS in y (x = x₀ + U⁻¹y): ``step_x`` maps a y-step to its x-step (U⁻¹·), ``grad_y`` an
    x-gradient to y (U⁻ᵀ·). Returns x, f, iterations, converged, message.

    In y the quadratic terms' Hessian is the identity, so the first direction is −∇f with unit
    step; later ones are the two-loop recursion over the last ``stop.memory`` pairs (a pair with
    no positive curvature is skipped). Every trial point is x + α·dx with dx = U⁻¹d computed
    once per iteration (the map is linear), α ≤ 1 capped so no coordinate moves more than
    ``cap`` m, and halved (or less, by a safeguarded quadratic fit) until Armijo holds; every
    iterate is snapped to the :data:`SNAP_M` grid.
    """
    x = _snap(x0)
    f, gx = fun(x)
    g = grad_y(gx)
    pairs: list[tuple[FloatArray, FloatArray, float]] = []
    for it in range(stop.max_iterations):
        if not np.isfinite(f):
            return x, f, it, False, "non-finite cost"
        if float(np.max(np.abs(g), initial=0.0)) <= stop.gradient_tolerance:
            return x, f, it, True, "gradient below tolerance"
        direction = _two_loop(g, pairs)
        slope = float(g @ direction)
        if not slope < 0.0:  # not a descent direction: restart from the gradient
            pairs.clear()
            direction, slope = -g, -float(g @ g)
        dx = step_x(direction)
        biggest = float(np.max(np.abs(dx)))
        alpha = min(1.0, cap / biggest) if biggest > 0 else 1.0
        for _ in range(MAX_BACKTRACKS):
            x_new = _snap(x + alpha * dx)
            if np.array_equal(x_new, x):
                return x, f, it, True, f"step below the {SNAP_M:.2g} m grid"
            f_new, gx_new = fun(x_new)
            if np.isfinite(f_new) and f_new <= f + ARMIJO * alpha * slope:
                break
            drop = f_new - f - alpha * slope  # > 0: the quadratic fit's curvature term
            fit = -slope * alpha * alpha / (2.0 * drop) if np.isfinite(drop) and drop > 0 else 0.0
            alpha = min(max(fit, 0.1 * alpha), 0.5 * alpha)
        else:
            return x, f, it, False, "line search found no decrease"
        g_new = grad_y(gx_new)
        s, yv = alpha * direction, g_new - g
        sy = float(s @ yv)
        if sy > 1e-10 * float(np.linalg.norm(s) * np.linalg.norm(yv)):
            pairs.append((s, yv, 1.0 / sy))
            if len(pairs) > stop.memory:
                pairs.pop(0)
        x, f, g = x_new, f_new, g_new
        if callback is not None:
            callback(it + 1, f)
    converged = float(np.max(np.abs(g), initial=0.0)) <= stop.gradient_tolerance
    return x, f, stop.max_iterations, converged, "iteration limit reached"


def _snap(x: FloatArray) -> FloatArray:
    """``x`` on the :data:`SNAP_M` grid (exact: multiplying by a power of two)."""
    return np.round(x * (1.0 / SNAP_M)) * SNAP_M


def _two_loop(g: FloatArray, pairs: list[tuple[FloatArray, FloatArray, float]]) -> FloatArray:
    """−H·g for the L-BFGS inverse-Hessian estimate H of the stored (s, y, 1/sᵀy) pairs."""
    q = g.copy()
    alphas = []
    for s, y, rho in reversed(pairs):
        a = rho * float(s @ q)
        q -= a * y
        alphas.append(a)
    if pairs:
        s, y, _ = pairs[-1]
        q *= float(s @ y) / float(y @ y)
    for (s, y, rho), a in zip(pairs, reversed(alphas), strict=True):
        q += (a - rho * float(y @ q)) * s
    return -q


def _identity_map(v: FloatArray) -> FloatArray:
    return v


def _cholesky_maps(H: Any, d: int):
    """x-step(y-step) = U⁻¹ y and ∇_y = U⁻ᵀ ∇_x for H = UᵀU (banded, bandwidth 3), per coordinate
    (LAPACK's triangular banded solve on the Cholesky factor)."""
    n = H.shape[0]
    ab = _upper_bands(H, 3)
    ab[3] += 1e-9 * max(float(ab[3].max()), 1e-12)  # keep it positive definite
    U = cholesky_banded(ab, lower=False)

    def step_x(y: FloatArray) -> FloatArray:
        return dtbtrs(U, y.reshape(n, d), uplo="U", trans="N")[0].reshape(-1)

    def grad_y(g: FloatArray) -> FloatArray:
        return dtbtrs(U, g.reshape(n, d), uplo="U", trans="T")[0].reshape(-1)

    return step_x, grad_y


def fit_terrain_height(
    Q: FloatArray, interval: float, world: PlanningMap, robot: RobotConfig, samples_per_knot: int = 4
) -> FloatArray:
    """Ground z control points minimising the terrain term plus z-jerk, given x, y (exact, linear).

    With x(t), y(t) fixed, ``w_t Σ (z − h(x, y) − ride_height)² + w_s ∫ z⃛² dt`` is quadratic in
    the free z control points, so its minimiser is one banded linear solve. The three control
    points at each end stay fixed (the piece starts and ends at rest on the terrain).
    """
    n = len(Q)
    if n <= 6:
        return Q
    u = np.linspace(0.0, n - 3.0, samples_per_knot * (n - 3) + 1)
    B0, _, _ = basis_matrices(n, u, sparse=True)
    P = B0 @ Q
    h, _ = world.terrain.height_at(P)
    target = h + robot.ride_height
    w = robot.planner.weights
    D3 = jerk_matrix(n, sparse=True)
    fixed = np.r_[0:3, n - 3 : n]
    z = Q[:, 2].copy()
    B0 = B0.tocsc()
    D3 = D3.tocsc()
    A = B0[:, 3 : n - 3]
    b = target - B0[:, fixed] @ z[fixed]
    k = (max(w.smoothness, 1e-9) / interval**5) ** 0.5
    S = D3[:, 3 : n - 3] * k
    c = -(D3[:, fixed] @ z[fixed]) * k
    wt = max(w.terrain, 1e-9)
    lhs = (wt * (A.T @ A) + S.T @ S).tocsr()
    rhs = wt * (A.T @ b) + S.T @ c
    z[3 : n - 3] = solveh_banded(_upper_bands(lhs, 3), rhs)
    out = Q.copy()
    out[:, 2] = z
    return out


def _upper_bands(M: Any, bandwidth: int) -> FloatArray:
    """Upper banded storage (bandwidth + 1, n) of a symmetric (sparse) matrix for ``solveh_banded``."""
    n = M.shape[0]
    ab = np.zeros((bandwidth + 1, n))
    for k in range(bandwidth + 1):
        ab[bandwidth - k, k:] = M.diagonal(k)
    return ab
