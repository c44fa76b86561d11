"""Re-calibration of the imagined cloud against the grown map: cold once, then warm.

Cold is :func:`tadreamer.calibration.calibrate` (stage 1's FoV and scale search, then stage 2's
hypotheses and refinement) on whatever the map holds. Warm refines the last result on the grown
map and skips the global search (the last map is already in the right basin): one round of
trimmed ICP for R, t and one common factor on the last result's axis ratios (stage 2's warm-up
estimator, with the same identity-centred pose prior), on the points near the route still ahead
(``focus``): the new returns add support far along the route, where the first frame's scale was
extrapolated, and that is where the remaining waypoints are. Freeing the three scales there was
tried first: on a slope the vertical scale traded against the tilt and ran from 0.99 to 0.15 over
eight iterations. A warm result at a scale bound or with a voiding warning falls back to a cold
calibration (said in ``how``). A cold calibration fits the measured points inside the imagining
camera's view (:func:`~tadreamer.mission.view.in_view`, ``camera_hfov`` or else ``image_hfov``):
the first frame at the start, the grown map's part in front of the camera after a re-imagination.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from tadreamer.calibration import Calibration, CalibrationOptions, calibrate, prepare_measured
from tadreamer.calibration.correspondences import MeasuredCloud, PairSet
from tadreamer.calibration.estimators import IsotropicSimilarityEstimator
from tadreamer.calibration.icp import run_icp
from tadreamer.calibration.settings import IcpSettings
from tadreamer.calibration.stage2 import pose_prior
from tadreamer.calibration.uncertainty import estimate_uncertainty, warned_axes
from tadreamer.calibration_record import CalibrationWarning, MapUncertainty, WarningCode
from tadreamer.frames import FloatArray
from tadreamer.mission.view import in_view
from tadreamer.scaled_transform import ScaledTransform

__all__ = ["Recalibration", "recalibrate"]

#: A warm start is near its optimum: one round of at most this many estimator updates.
WARM_ITERATIONS = 15


@dataclass(frozen=True, eq=False)
class Recalibration:
    """A calibration and how it was reached: ``how`` is "cold", "warm" or "cold (warm fell back:
    …)"; ``seconds`` its wall time; ``measured_points`` the map size it used."""

    calibration: Calibration
    how: str
    seconds: float
    measured_points: int

    def to_dict(self) -> dict[str, object]:
        return {
            "how": self.how,
            "seconds": self.seconds,
            "measured_points": self.measured_points,
            "calibration": self.calibration.to_dict(),
        }


def recalibrate(
    imagined: FloatArray,
    measured: FloatArray,
    image_hfov: float,
    *,
    camera_hfov: float | None = None,
    previous: Calibration | None = None,
    options: CalibrationOptions | None = None,
    focus: FloatArray | None = None,
    focus_radius: float = 4.0,
) -> Recalibration:
    """Calibrate ``imagined`` (N, 3, ``start``) against ``measured`` (M, 3, ``start``): cold
    without ``previous`` (on the measured points in the camera's view), else warm from it (see
    the module docstring), on the points within ``focus_radius`` of ``focus`` (K, 3, ``start``:
    the route ahead) when enough lie there."""
    options = options or CalibrationOptions()
    started = time.perf_counter()
    if previous is None or previous.must_not_use:
        seen = in_view(measured, camera_hfov or image_hfov)
        cal = calibrate(imagined, seen, image_hfov, camera_hfov=camera_hfov, options=options)
        return Recalibration(cal, "cold", time.perf_counter() - started, len(seen))
    if focus is not None and len(focus) and focus_radius > 0:
        imagined, measured = _near(imagined, measured, previous, np.asarray(focus), focus_radius, options)
    warm, why = _warm(imagined, measured, previous, options)
    if warm is not None:
        return Recalibration(warm, "warm", time.perf_counter() - started, len(measured))
    seen = in_view(measured, camera_hfov or image_hfov)
    cal = calibrate(imagined, seen, image_hfov, camera_hfov=camera_hfov, options=options)
    return Recalibration(cal, f"cold (warm fell back: {why})", time.perf_counter() - started, len(seen))


def _near(
    imagined: FloatArray,
    measured: FloatArray,
    previous: Calibration,
    focus: FloatArray,
    radius: float,
    options: CalibrationOptions,
) -> tuple[FloatArray, FloatArray]:
    """The imagined points (placed by ``previous``) and measured points within ``radius`` of
    ``focus``; all of them when fewer than ``10 · warnings.min_points`` of either lie there."""
    tree = cKDTree(focus)
    d_im, _ = tree.query(previous.apply_points(imagined), distance_upper_bound=radius)
    d_me, _ = tree.query(measured, distance_upper_bound=radius)
    keep_im, keep_me = np.isfinite(d_im), np.isfinite(d_me)
    enough = 10 * options.warnings.min_points
    if keep_im.sum() < enough or keep_me.sum() < enough:
        return imagined, measured
    return imagined[keep_im], measured[keep_me]


def _warm(
    imagined: FloatArray, measured: FloatArray, previous: Calibration, options: CalibrationOptions
) -> tuple[Calibration | None, str]:
    started = time.perf_counter()
    if min(len(imagined), len(measured)) < options.warnings.min_points:
        return None, "too few points"
    with threadpool_limits(1):
        prepared = prepare_measured(measured, options)
        rng = np.random.default_rng(options.seed)
        fit = imagined
        if len(fit) > options.max_imagined_points:
            fit = fit[np.sort(rng.choice(len(fit), options.max_imagined_points, replace=False))]
        lo, hi = options.scales.bounds
        prior = pose_prior(options.stage2, prepared.median_range)
        estimator = IsotropicSimilarityEstimator(lo, hi, shape=previous.scale, prior=prior)
        start = previous.transform
        settings = IcpSettings.sized(
            options, options.stage2.refine_points, iterations=WARM_ITERATIONS, rounds=1
        )
        targets_n = min(len(prepared), options.stage2.refine_points)
        targets = prepared.points[np.sort(rng.choice(len(prepared), targets_n, replace=False))]
        icp = run_icp(fit, prepared, estimator, start, settings, rng, targets, stage="mission-warm")
        t = icp.transform
        inlier = prepared.inlier_distance(options)
        pairs = icp.pairs
        rmse = pairs.rmse if len(pairs.weights) else math.nan
        overlap = pairs.overlap(inlier) if len(pairs.weights) else 0.0
        uncertainty = _warm_uncertainty(pairs, t, prepared, previous, options)
    warnings: list[CalibrationWarning] = []
    if overlap < options.warnings.min_overlap:
        warnings.append(
            CalibrationWarning(
                WarningCode.LOW_OVERLAP,
                f"only {100 * overlap:.0f}% of measured points lie within {inlier:.3g} m of the "
                f"calibrated imagined cloud (minimum {100 * options.warnings.min_overlap:.0f}%)",
            )
        )
    at_bound = [
        k
        for k in range(3)
        if math.isclose(t.scale[k], lo, rel_tol=1e-6) or math.isclose(t.scale[k], hi, rel_tol=1e-6)
    ]
    if at_bound:
        return None, f"scale at its bound on axis {'xyz'[at_bound[0]]}"
    cal = Calibration(
        method=f"{previous.method} (warm)",
        scale=t.scale,
        rotation=t.rotation,
        translation=t.translation,
        stage1=previous.stage1,
        rmse=rmse,
        overlap=overlap,
        iterations=icp.iterations,
        converged=icp.converged,
        warnings=tuple(warnings),
        timing={
            "stage1_s": 0.0,
            "stage2_s": time.perf_counter() - started,
            "total_s": time.perf_counter() - started,
        },
        stage2_scale=t.scale / previous.stage1.scale if _positive(previous.stage1.scale) else np.ones(3),
        inlier_distance=inlier,
        options=options.to_dict(),
        seed=options.seed,
        uncertainty=uncertainty,
    )
    if cal.must_not_use:
        return None, "; ".join(str(w) for w in cal.warnings)
    return cal, ""


def _warm_uncertainty(
    pairs: PairSet,
    transform: ScaledTransform,
    prepared: MeasuredCloud,
    previous: Calibration,
    options: CalibrationOptions,
) -> MapUncertainty | None:
    """The bound a warm result states on each point, as a cold one does (the block jackknife over
    its final pairs, :func:`~tadreamer.calibration.uncertainty.estimate_uncertainty`), on the grown
    map: more support along the route shrinks it. The axes the previous result could not observe
    stay weak (a warm start keeps their ratios). None with too few pairs to say."""
    if len(pairs.weights) < 3:
        return None
    weak = warned_axes(previous.warnings)
    return estimate_uncertainty(pairs, transform, prepared.points, prepared.extent, options, weak)


def _positive(scale: object) -> bool:
    s = np.asarray(scale, dtype=np.float64).reshape(-1)
    return s.shape == (3,) and bool(np.all(np.isfinite(s)) and np.all(s > 0))
