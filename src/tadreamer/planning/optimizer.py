"""L-BFGS over the free control points of one mode-tagged B-spline piece.

The first and last three control points are fixed (rest at the piece's ends); the others move.
Costs are evaluated at fixed parameters, so every term is a matrix product plus a pointwise
function and the objective's gradient is exact. BLAS runs single-threaded (the planner wraps
the solve in ``threadpoolctl.threadpool_limits(1)``): for these small dense products threading
only adds overhead.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from tadreamer.frames import FloatArray
from tadreamer.planning import costs
from tadreamer.planning.bspline import basis_matrices, jerk_matrix
from tadreamer.planning.config import RobotConfig, StoppingCriteria
from tadreamer.planning.mapping import PlanningMap
from tadreamer.types import Mode

__all__ = ["OptimizationResult", "PieceProblem", "optimize_piece"]

Callback = Callable[[int, float], None]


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
        B0, B1, B2 = basis_matrices(n, u)
        W, _, _ = basis_matrices(n, self.ref_params) if len(self.ref_params) else (np.zeros((0, n)),) * 3
        self._cache.update(B0=B0, B1=B1, B2=B2, W=W, D3=jerk_matrix(n))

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
        safe = self.robot.radius + self.robot.planner.safety_margin
        out: dict[str, tuple[float, FloatArray]] = {}

        def add(name: str, weight: float, cost: float, gP=None, gV=None, gA=None) -> None:
            g = np.zeros_like(Q)
            if gP is not None:
                g += c["B0"].T @ gP
            if gV is not None:
                g += c["B1"].T @ gV / dt
            if gA is not None:
                g += c["B2"].T @ gA / dt**2
            out[name] = (weight * cost, weight * g)

        js, jg = costs.smoothness_cost(Q, c["D3"], dt)
        out["smoothness"] = (wts.smoothness * js, wts.smoothness * jg)
        out["velocity"] = _chain(c["B1"].T / dt, costs.limit_cost(V, lim.max_speed), wts.velocity)
        out["acceleration"] = _chain(
            c["B2"].T / dt**2, costs.limit_cost(A, lim.max_acceleration), wts.acceleration
        )
        if len(self.references):
            wc, wg = costs.waypoint_cost(c["W"] @ Q, self.references)
            out["waypoint"] = (wts.waypoint * wc, wts.waypoint * (c["W"].T @ wg))
        eps = 0.25 * self.robot.planner.moving_speed
        if ground:
            out["clearance"] = _chain(
                c["B0"].T, costs.clearance_2d_cost(P, self.world.band, safe), wts.clearance
            )
            kc, kv, ka = costs.curvature_cost(V, A, self.robot.ground.max_curvature * 0.95, eps)
            add("curvature", wts.curvature, kc, gV=kv, gA=ka)
            yc, yv, ya = costs.yaw_rate_cost(V, A, self.robot.ground.max_yaw_rate * 0.95, eps)
            add("yaw_rate", wts.yaw_rate, yc, gV=yv, gA=ya)
        else:
            out["clearance"] = _chain(
                c["B0"].T, costs.clearance_3d_cost(P, self.world.esdf, safe), wts.clearance
            )
            out["flight_height"] = _chain(
                c["B0"].T,
                costs.flight_height_cost(P, self.world.terrain, self.robot.air.min_flight_height),
                wts.flight_height,
            )
        return out

    def objective(self, x: FloatArray) -> tuple[float, FloatArray]:
        """Total cost and its gradient with respect to the free control points (flattened)."""
        terms = self.terms(self.full(x))
        f = sum(v[0] for v in terms.values())
        g = sum(v[1] for v in terms.values())
        return float(f), np.ascontiguousarray(g[3 : len(g) - 3][:, self.dims]).reshape(-1)


def _chain(BT: FloatArray, term: tuple[float, FloatArray], weight: float) -> tuple[float, FloatArray]:
    cost, grad = term
    return weight * cost, weight * (BT @ grad)


@dataclass(frozen=True)
class OptimizationResult:
    """Optimised control points (n, 3), final cost, iterations, whether L-BFGS reported success."""

    control_points: FloatArray
    cost: float
    iterations: int
    converged: bool
    message: str


def optimize_piece(
    problem: PieceProblem, stopping: StoppingCriteria | None = None, callback: Callback | None = None
) -> OptimizationResult:
    """Minimise the piece's cost with L-BFGS (scipy) from its initial control points."""
    stop = stopping or problem.robot.planner.stopping
    if problem.n_free == 0:
        f, _ = problem.objective(np.zeros(0))
        return OptimizationResult(problem.control_points.copy(), f, 0, True, "no free control points")
    x0 = problem.initial()
    it = [0]

    def cb(xk: FloatArray) -> None:
        it[0] += 1
        if callback is not None:
            callback(it[0], problem.objective(xk)[0])

    res = minimize(
        problem.objective,
        x0,
        jac=True,
        method="L-BFGS-B",
        callback=cb,
        options={
            "maxiter": stop.max_iterations,
            "gtol": stop.gradient_tolerance,
            "ftol": stop.relative_cost_tolerance,
            "maxcor": stop.memory,
        },
    )
    Q = problem.full(res.x)
    if problem.mode is Mode.GROUND:
        Q = fit_terrain_height(Q, problem.interval, problem.world, problem.robot)
    return OptimizationResult(Q, float(res.fun), int(res.nit), bool(res.success), str(res.message))


def fit_terrain_height(
    Q: FloatArray, interval: float, world: PlanningMap, robot: RobotConfig, samples_per_knot: int = 4
) -> FloatArray:
    """Ground z control points minimising the terrain term plus z-jerk, given x, y (exact, linear).

    With x(t), y(t) fixed, ``w_t Σ (z − h(x, y) − ride_height)² + w_s ∫ z⃛² dt`` is quadratic in
    the free z control points, so its minimiser is one small linear solve. The three control
    points at each end stay fixed (the piece starts and ends at rest on the terrain).
    """
    n = len(Q)
    if n <= 6:
        return Q
    u = np.linspace(0.0, n - 3.0, samples_per_knot * (n - 3) + 1)
    B0, _, _ = basis_matrices(n, u)
    P = B0 @ Q
    h, _ = world.terrain.height_at(P)
    target = h + robot.ride_height
    w = robot.planner.weights
    D3 = jerk_matrix(n)
    free = slice(3, n - 3)
    fixed = np.r_[0:3, n - 3 : n]
    z = Q[:, 2].copy()
    A = B0[:, free]
    b = target - B0[:, fixed] @ z[fixed]
    S = D3[:, free] * (max(w.smoothness, 1e-9) / interval**5) ** 0.5
    c = -(D3[:, fixed] @ z[fixed]) * (max(w.smoothness, 1e-9) / interval**5) ** 0.5
    wt = max(w.terrain, 1e-9)
    lhs = wt * A.T @ A + S.T @ S
    rhs = wt * A.T @ b + S.T @ c
    z[free] = np.linalg.solve(lhs, rhs)
    out = Q.copy()
    out[:, 2] = z
    return out
