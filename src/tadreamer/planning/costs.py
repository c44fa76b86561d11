"""Cost terms of the trajectory optimiser. Each returns (cost, gradient) for the samples it reads.

Samples are positions P, velocities V, accelerations A (m, 3) at fixed spline parameters; the
optimiser chains the gradients back to control points. Penalties are squared hinges so each
term is C¹; ``eps`` regularises planar quantities near standstill (m/s). The planar terms
(curvature, heading rate) divide by powers of the speed, so a trial step that nearly stops a
sample with some acceleration left made them reach ~1e300: their hinge grows quadratically only
up to a 100 % excess and linearly beyond (:func:`_huber`), the same cost at and near a feasible
optimum, bounded growth where the line search probes far away.
"""

from __future__ import annotations

import numpy as np

from tadreamer.frames import FloatArray
from tadreamer.planning.esdf import BandField, DistanceField
from tadreamer.planning.terrain import TerrainMap

__all__ = [
    "clearance_2d_cost",
    "clearance_3d_cost",
    "curvature_cost",
    "flight_height_cost",
    "limit_cost",
    "smoothness_cost",
    "terrain_cost",
    "waypoint_cost",
    "yaw_rate_cost",
]

Grad = FloatArray


def smoothness_cost(Q: FloatArray, D3: FloatArray, interval: float) -> tuple[float, Grad]:
    """∫|jerk|² dt of a uniform cubic B-spline: jerk is constant per segment, ``D3 Q / Δt³``."""
    J = D3 @ Q / interval**3
    cost = float(np.sum(J * J)) * interval
    return cost, (2.0 * interval / interval**3) * (D3.T @ J)


def limit_cost(X: FloatArray, limit: float) -> tuple[float, Grad]:
    """Σ max(0, |x|² − L²)² / L⁴ over samples X (m, d): speed or acceleration limit L."""
    sq = np.sum(X * X, axis=1)
    h = np.maximum(sq - limit * limit, 0.0)
    L4 = limit**4
    return float(np.sum(h * h)) / L4, (4.0 / L4) * h[:, None] * X


def clearance_3d_cost(P: FloatArray, field: DistanceField, safe: float) -> tuple[float, Grad]:
    """Σ max(0, d_safe − d(p))² with the 3-D signed distance field."""
    d, gd = field.query(P)
    h = np.maximum(safe - d, 0.0)
    return float(np.sum(h * h)), -2.0 * h[:, None] * gd


def clearance_2d_cost(P: FloatArray, band: BandField, safe: float) -> tuple[float, Grad]:
    """Σ max(0, d_safe − d(x, y))² with the ground body-band field (z has no influence)."""
    d, gd = band.query(P)
    h = np.maximum(safe - d, 0.0)
    g = np.zeros_like(P)
    g[:, :2] = -2.0 * h[:, None] * gd
    return float(np.sum(h * h)), g


def _huber(r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """φ(r) = r² for r ≤ 1, 2r − 1 beyond (r ≥ 0: a relative excess), and φ'(r)."""
    big = r > 1.0
    return np.where(big, 2.0 * r - 1.0, r * r), np.where(big, 2.0, 2.0 * r)


def _planar(V: FloatArray, A: FloatArray, eps: float) -> tuple[FloatArray, ...]:
    vx, vy, ax, ay = V[:, 0], V[:, 1], A[:, 0], A[:, 1]
    c = vx * ay - vy * ax
    E = vx * vx + vy * vy + eps * eps
    return vx, vy, ax, ay, c, E


def curvature_cost(V: FloatArray, A: FloatArray, kappa_max: float, eps: float) -> tuple[float, Grad, Grad]:
    """Σ φ(max(0, κ²/κ_max² − 1)) with the planar curvature κ² = (vₓa_y − v_ya_x)² / (|v|² + ε²)³
    (φ: :func:`_huber`; below a 100 % excess this is Σ max(0, κ² − κ_max²)² / κ_max⁴)."""
    vx, vy, ax, ay, c, E = _planar(V, A, eps)
    D = E**3
    k2 = c * c / D
    phi, dphi = _huber(np.maximum(k2 / kappa_max**2 - 1.0, 0.0))
    w = dphi / kappa_max**2
    gV = np.zeros_like(V)
    gA = np.zeros_like(A)
    gV[:, 0] = w * (2 * c * ay / D - 6 * c * c * vx / (D * E))
    gV[:, 1] = w * (-2 * c * ax / D - 6 * c * c * vy / (D * E))
    gA[:, 0] = w * (-2 * c * vy / D)
    gA[:, 1] = w * (2 * c * vx / D)
    return float(np.sum(phi)), gV, gA


def yaw_rate_cost(V: FloatArray, A: FloatArray, rate_max: float, eps: float) -> tuple[float, Grad, Grad]:
    """Σ φ(max(0, ω²/ω_max² − 1)), ω = (vₓa_y − v_ya_x) / (|v|² + ε²) the heading rate (φ as in
    :func:`curvature_cost`)."""
    vx, vy, ax, ay, c, E = _planar(V, A, eps)
    E2 = E * E
    w2 = c * c / E2
    phi, dphi = _huber(np.maximum(w2 / rate_max**2 - 1.0, 0.0))
    w = dphi / rate_max**2
    gV = np.zeros_like(V)
    gA = np.zeros_like(A)
    gV[:, 0] = w * (2 * c * ay / E2 - 4 * c * c * vx / (E2 * E))
    gV[:, 1] = w * (-2 * c * ax / E2 - 4 * c * c * vy / (E2 * E))
    gA[:, 0] = w * (-2 * c * vy / E2)
    gA[:, 1] = w * (2 * c * vx / E2)
    return float(np.sum(phi)), gV, gA


def terrain_cost(P: FloatArray, terrain: TerrainMap, ride_height: float) -> tuple[float, Grad]:
    """Σ (z − h(x, y) − ride_height)²: rolling samples stay on the terrain surface."""
    h, gh = terrain.height_at(P)
    e = P[:, 2] - h - ride_height
    g = np.empty_like(P)
    g[:, 0] = -2.0 * e * gh[:, 0]
    g[:, 1] = -2.0 * e * gh[:, 1]
    g[:, 2] = 2.0 * e
    return float(np.sum(e * e)), g


def flight_height_cost(P: FloatArray, terrain: TerrainMap, min_height: float) -> tuple[float, Grad]:
    """Σ max(0, h(x, y) + h_min − z)²: flying samples stay above the minimum flight height."""
    h, gh = terrain.height_at(P)
    e = np.maximum(h + min_height - P[:, 2], 0.0)
    g = np.empty_like(P)
    g[:, 0] = 2.0 * e * gh[:, 0]
    g[:, 1] = 2.0 * e * gh[:, 1]
    g[:, 2] = -2.0 * e
    return float(np.sum(e * e)), g


def waypoint_cost(P: FloatArray, references: FloatArray) -> tuple[float, Grad]:
    """Σ |p(t_k) − w_k|²: soft pull of the curve towards the reference waypoints."""
    d = P - references
    return float(np.sum(d * d)), 2.0 * d
