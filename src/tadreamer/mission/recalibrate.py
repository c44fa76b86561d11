"""Re-calibration of the imagined cloud against the grown map: cold once, then warm.

Cold is :func:`tadreamer.calibration.calibrate` (stage 1's FoV and scale search, then stage 2's
hypotheses and refinement) on the frame the route was imagined from (``frame``: the first frame at
the start, the frame a re-imagination was made from after one), inside the imagining camera's view
(:func:`~tadreamer.mission.view.in_view`, ``camera_hfov`` or else ``image_hfov``). That is what
the calibration assumes (the first imagined and measured frames share the camera) and it does not
change while the robot moves, so a cold calibration of a route does not drift. The grown map in
that camera's view did: it reaches past the imagined cloud (older frames, other viewpoints), and
stage 1's spread comparison stretched the imagined cloud over it (square seed 0's second
re-imagined route: scale 3.8 on the 86 000 in-view points, 1.1 on its frame; the sim's linear
truth 0.96).

Warm refines the last result on the grown map and skips the global search (the last map is
already in the right basin): one round of trimmed ICP for R, t and one common factor on the last
result's axis ratios (stage 2's warm-up estimator, with the same identity-centred pose prior), on
the points near the route still ahead (``focus``): the new returns add support far along the route,
where the first frame's scale was extrapolated, and that is where the remaining waypoints are.
Freeing the three scales there was tried first: on a slope the vertical scale traded against the
tilt and ran from 0.99 to 0.15 over eight iterations. A warm result whose overlap is short or whose
scale jumps by more than :data:`MAX_WARM_STEP` keeps the last calibration (``how`` says why): once
the robot leaves the spot a route was imagined from, the map near the route ahead holds much the
imagined cloud never covered (square seed 0: 17 % overlap, where the same calibration had 71 % on
the imagining camera's view), and the cold fallback that replaced it drifted. A warm result at a
scale bound, or with too few points, falls back to a cold calibration (on ``frame``).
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
#: A warm step that changes the common scale factor by more than this ratio (either way) keeps
#: the last calibration: it starts in the last result's basin, so a jump that large is a fit to
#: something else (on square seed 0 no warm step moved the scale by more than 5 %).
MAX_WARM_STEP = 1.25


@dataclass(frozen=True, eq=False)
class Recalibration:
    """A calibration and how it was reached: ``how`` is "cold", "warm", "warm (kept the last: …)"
    (the last calibration, unchanged) or "cold (warm fell back: …)"; ``seconds`` its wall time;
    ``measured_points`` the number of measured points it used."""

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
    frame: FloatArray | None = None,
) -> Recalibration:
    """Calibrate ``imagined`` (N, 3, ``start``) against ``measured`` (M, 3, ``start``): cold
    without ``previous`` (on the points of ``frame``, the frame the route was imagined from, in
    the camera's view; ``measured`` when None), else warm from it (see the module docstring), on
    the points within ``focus_radius`` of ``focus`` (K, 3, ``start``: the route ahead) when enough
    lie there."""
    options = options or CalibrationOptions()
    started = time.perf_counter()
    seen_by = measured if frame is None else np.asarray(frame, dtype=np.float64).reshape(-1, 3)
    if previous is None or previous.must_not_use:
        seen = in_view(seen_by, camera_hfov or image_hfov)
        cal = calibrate(imagined, seen, image_hfov, camera_hfov=camera_hfov, options=options)
        return Recalibration(cal, "cold", time.perf_counter() - started, len(seen))
    whole, near = measured, imagined
    if focus is not None and len(focus) and focus_radius > 0:
        near, measured = _near(imagined, measured, previous, np.asarray(focus), focus_radius, options)
    warm, why, then = _warm(near, measured, previous, options)
    if then == "short":  # the support moved off the imagined cloud, or the world disagrees with it
        agree = _view_overlap(imagined, whole, previous, camera_hfov or image_hfov, options)
        here = f"{100 * agree:.0f}% in the imagining camera's view"
        if agree < options.warnings.min_overlap and warm is not None:  # voided: the loop re-imagines
            return Recalibration(warm, f"warm ({here})", time.perf_counter() - started, len(measured))
        why, then = f"{why}; {here}", "keep"
    if then == "keep":
        return Recalibration(
            previous, f"warm (kept the last: {why})", time.perf_counter() - started, len(measured)
        )
    if warm is not None:
        return Recalibration(warm, "warm", time.perf_counter() - started, len(measured))
    seen = in_view(seen_by, camera_hfov or image_hfov)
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
) -> tuple[Calibration | None, str, str]:
    """The warm result, why it is not taken as it is, and what then: "use" it, "keep" the last
    calibration, fall back to a "cold" one (no result), or its overlap is "short" (the result
    carries the low-overlap warning)."""
    started = time.perf_counter()
    if min(len(imagined), len(measured)) < options.warnings.min_points:
        return None, "too few points", "cold"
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
        return None, f"scale at its bound on axis {'xyz'[at_bound[0]]}", "cold"
    step = _scale_step(t.scale, previous.scale)
    if step > MAX_WARM_STEP:
        return None, f"the scale moved by a factor {step:.2f} (more than {MAX_WARM_STEP:g})", "keep"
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
    if cal.must_not_use:  # (the only voiding warning a warm step gives)
        return cal, "; ".join(str(w) for w in cal.warnings), "short"
    return cal, "", "use"


def _view_overlap(
    imagined: FloatArray, measured: FloatArray, last: Calibration, hfov: float, options: CalibrationOptions
) -> float:
    """The share of the measured points in the imagining camera's view, within the x-y box of the
    imagined cloud placed by ``last``, that lie within the inlier distance of it: where the
    route was imagined, whether the map still agrees with the imagination (0 with too few)."""
    placed = last.apply_points(imagined)
    seen = in_view(measured, hfov)
    lo, hi = placed[:, :2].min(axis=0), placed[:, :2].max(axis=0)
    seen = seen[np.all((seen[:, :2] >= lo) & (seen[:, :2] <= hi), axis=1)]
    if min(len(seen), len(placed)) < options.warnings.min_points:
        return 0.0
    inlier = prepare_measured(seen, options).inlier_distance(options)
    d, _ = cKDTree(placed).query(seen, distance_upper_bound=inlier)
    return float(np.mean(np.isfinite(d)))


def _scale_step(scale: object, last: object) -> float:
    """The largest factor (>= 1) by which an axis scale moved from ``last``; inf when undefined."""
    s, p = np.asarray(scale, dtype=np.float64), np.asarray(last, dtype=np.float64)
    if not (_positive(s) and _positive(p)):
        return math.inf
    return float(np.exp(np.max(np.abs(np.log(s / p)))))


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
