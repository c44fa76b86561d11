"""The bound stated on every calibrated point: the fit's own uncertainty, by a block jackknife.

The pairs at the final map are not independent samples: the imagination's errors (depth warp,
a smooth depth field, the FoV error) are smooth over the image, so neighbouring residuals share
them, and a covariance from iid residuals (or an iid bootstrap) would shrink with the number of
pairs and state centimetres where the map is off by decimetres. The pairs are therefore grouped
into spatial blocks of the measured cloud (quantile bins of azimuth, elevation and range from
the camera), and the delete-one-block jackknife of one Gauss–Newton step says how far the map
moves when a part of the scene is left out: if the near ground asks for another scale than the
far wall, the scale's variance shows it. Each deletion is a 9×9 solve on block sums of JᵀWJ and
JᵀWr, so the whole estimate costs one pass over the pairs.

:class:`~tadreamer.calibration_record.MapUncertainty` adds the extrapolation beyond the measured
support and the route's own drift, and turns the covariance into a 95 % radius per point.
A scale axis the method could not observe (``unobservable-axis``: kept at its stage-1 value) adds
``uncertainty.weak_axis_sigma`` as the 1σ of its log-scale along the valley the pairs cannot see
(:func:`weak_axis_covariance`): on the synthetic cases such locked axes were off by up to a
third, with nothing measured to say so.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from tadreamer.calibration.correspondences import PairSet
from tadreamer.calibration.options import CalibrationOptions
from tadreamer.calibration_record import CalibrationWarning, MapUncertainty, WarningCode
from tadreamer.frames import FloatArray
from tadreamer.scaled_transform import ScaledTransform

__all__ = [
    "block_jackknife_covariance",
    "design_covariance",
    "estimate_uncertainty",
    "spatial_blocks",
    "warned_axes",
    "weak_axis_covariance",
]

#: How both unobservable-axis messages name their axis.
_AXIS_NAMED = re.compile(r"the ([xyz]) scale")

#: Relative ridge on the information matrix, so a direction the pairs do not fix stays finite.
_RIDGE = 1e-9
#: Prior 1σ on every parameter (log-scale, rad, t / length): about the stage-2 factor bounds [0.5, 2].
_PRIOR_SIGMA = 0.35
#: Fewest pairs a block needs to count as one jackknife sample.
_MIN_BLOCK_PAIRS = 10


def estimate_uncertainty(
    pairs: PairSet,
    transform: ScaledTransform,
    measured_points: FloatArray,
    length: float,
    options: CalibrationOptions,
    weak: NDArray[np.bool_] | None = None,
) -> MapUncertainty:
    """The :class:`MapUncertainty` of ``transform`` from its final ``pairs`` (``length``: the
    measured cloud's extent, m, which makes the translation block dimensionless; ``weak`` (3,):
    the scale axes the method could not observe, see :func:`warned_axes`)."""
    weak = np.zeros(3, dtype=bool) if weak is None else weak
    blocks = spatial_blocks(pairs.target, options.uncertainty.blocks)
    covariance = block_jackknife_covariance(pairs, transform, length, blocks)
    covariance = covariance + design_covariance(pairs, transform, length, blocks)
    covariance = covariance + weak_axis_covariance(
        pairs, transform, length, weak, options.uncertainty.weak_axis_sigma
    )
    ranges = np.linalg.norm(measured_points, axis=1)
    support = float(np.percentile(ranges, 95.0)) if len(ranges) else 0.0
    return MapUncertainty(
        covariance,
        length,
        support,
        options.uncertainty.beyond_support,
        options.uncertainty.route_drift,
    )


def weak_axis_covariance(
    pairs: PairSet, transform: ScaledTransform, length: float, weak: NDArray[np.bool_], sigma: float
) -> FloatArray:
    """(9, 9) Σ σ²·v·vᵀ over the ``weak`` scale axes k, v the valley the pairs cannot see: log s_k
    changes by 1 while t follows so the pairs' centroid stays put (δt = −R·e_k·s_k·c̄_k). A view of
    mostly ground fixes where the ground is (s_z·ĥ + t_z), not s_z: a waypoint above it then
    moves by δ log s_z times its height above the matched points."""
    out = np.zeros((9, 9))
    w = pairs.weights
    if len(w) == 0 or float(np.sum(w)) <= 0 or sigma <= 0:
        return out
    centroid = np.sum(w[:, None] * pairs.source, axis=0) / float(np.sum(w))
    for k in np.flatnonzero(np.asarray(weak, dtype=bool)):
        v = np.zeros(9)
        v[k] = 1.0
        v[6:] = -transform.rotation[:, k] * transform.scale[k] * centroid[k] / max(length, 1e-12)
        out += sigma**2 * np.outer(v, v)
    return out


def warned_axes(warnings: Sequence[CalibrationWarning]) -> NDArray[np.bool_]:
    """(3,) the scale axes an ``unobservable-axis`` warning of the method names (both of its
    tests say "the <axis> scale"): kept at the stage-1 value, which nothing measured checks."""
    out = np.zeros(3, dtype=bool)
    for w in warnings:
        if w.code is WarningCode.UNOBSERVABLE_AXIS:
            for match in _AXIS_NAMED.finditer(w.message):
                out["xyz".index(match.group(1))] = True
    return out


def spatial_blocks(points: FloatArray, per_axis: int) -> NDArray[np.intp]:
    """(N,) block index of each point: quantile bins of azimuth, elevation and range (``start``
    frame, seen from the camera at the origin), ``per_axis`` bins each."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    coords = (
        np.arctan2(p[:, 1], p[:, 0]),
        np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1])),
        np.linalg.norm(p, axis=1),
    )
    index = np.zeros(len(p), dtype=np.intp)
    qs = np.linspace(0.0, 1.0, per_axis + 1)[1:-1]
    for c in coords:
        edges = np.quantile(c, qs) if len(c) else np.zeros(0)
        index = index * per_axis + np.searchsorted(edges, c, side="right")
    return index


def design_covariance(
    pairs: PairSet, transform: ScaledTransform, length: float, blocks: NDArray[np.intp]
) -> FloatArray:
    """(9, 9) σ²·(H + σ²/σ₀²·I)⁻¹ / B: the least-squares covariance with the residual variance
    σ² (weighted mean squared pair distance) and as many independent samples as there are
    blocks B (neighbouring residuals share the imagination's smooth errors, so the pairs do
    not count one by one), under a prior σ₀ = ``_PRIOR_SIGMA`` on every parameter that keeps a
    direction the pairs do not fix (an unobservable axis) large but finite. H is the weighted
    mean JᵀJ. The jackknife alone misses a bias the blocks share (pairing a noisy surface with
    its nearest neighbours biases the scale by about the residual level on every block)."""
    w = pairs.weights
    total = float(np.sum(w))
    if len(w) == 0 or total <= 0:
        return np.zeros((9, 9))
    J = transform.jacobian(pairs.source, max(length, 1e-12))
    H = np.einsum("n,nij,nik->jk", w, J, J) / total
    variance = float(np.sum(w * np.sum((pairs.target - transform.apply(pairs.source)) ** 2, axis=1))) / total
    n_blocks = max(len(np.unique(blocks)), 1)
    prior = variance / _PRIOR_SIGMA**2 * np.eye(9)
    return variance / n_blocks * np.linalg.inv(H + prior)


def block_jackknife_covariance(
    pairs: PairSet, transform: ScaledTransform, length: float, blocks: NDArray[np.intp]
) -> FloatArray:
    """(9, 9) delete-one-block jackknife covariance of (log s, rotation vector, t / length).

    Per block b, the Gauss–Newton step from ``transform`` on all pairs but b's,
    δ_b = (H − H_b)⁻¹ (g − g_b), with H = Σ w·JᵀJ and g = Σ w·Jᵀr (r = target − mapped
    source); the covariance is (B − 1)/B · Σ (δ_b − δ̄)(δ_b − δ̄)ᵀ. Zero with fewer than two
    usable blocks (nothing to compare)."""
    if len(pairs.weights) == 0:
        return np.zeros((9, 9))
    J = transform.jacobian(pairs.source, max(length, 1e-12))
    r = pairs.target - transform.apply(pairs.source)
    w = pairs.weights
    _, block, counts = np.unique(blocks, return_inverse=True, return_counts=True)
    n_blocks = len(counts)
    H_b = np.zeros((n_blocks, 9, 9))
    g_b = np.zeros((n_blocks, 9))
    np.add.at(H_b, block, np.einsum("n,nij,nik->njk", w, J, J))
    np.add.at(g_b, block, np.einsum("n,nij,ni->nj", w, J, r))
    usable = counts >= _MIN_BLOCK_PAIRS
    if usable.sum() < 2:
        return np.zeros((9, 9))
    H, g = H_b.sum(axis=0), g_b.sum(axis=0)
    ridge = _RIDGE * max(float(np.trace(H)) / 9.0, 1e-300) * np.eye(9)
    steps = np.linalg.solve(H[None] - H_b[usable] + ridge, (g[None] - g_b[usable])[..., None])[..., 0]
    deviation = steps - steps.mean(axis=0)
    k = len(steps)
    return (k - 1) / k * deviation.T @ deviation
