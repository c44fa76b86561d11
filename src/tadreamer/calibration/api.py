"""``calibrate()``: one call, one :class:`Calibration`."""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import threadpool_limits

from tadreamer.calibration.correspondences import (
    CorrespondenceFinder,
    MeasuredCloud,
    PairSet,
    prepare_measured,
    subsample,
)
from tadreamer.calibration.fov import validate_hfov
from tadreamer.calibration.icp import IterationCallback
from tadreamer.calibration.options import CalibrationOptions
from tadreamer.calibration.problem import CalibrationProblem, MethodOutcome
from tadreamer.calibration.registry import get_method
from tadreamer.calibration.result import Calibration, Stage1Result
from tadreamer.calibration.seeds import Stream, generator
from tadreamer.calibration.settings import IcpSettings
from tadreamer.calibration.uncertainty import estimate_uncertainty, warned_axes
from tadreamer.calibration_record import CalibrationWarning, MapUncertainty, WarningCode
from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame
from tadreamer.scaled_transform import ScaledTransform, rotation_angle
from tadreamer.types import PointCloud

__all__ = ["calibrate"]

#: Below this many points in either cloud nothing can be estimated: the identity comes back.
MIN_SOLVABLE_POINTS = 10


def calibrate(
    imagined: PointCloud | ArrayLike,
    measured: PointCloud | MeasuredCloud | ArrayLike,
    image_hfov: float,
    *,
    method: str = "ours",
    camera_hfov: float | None = None,
    options: CalibrationOptions | None = None,
    callback: IterationCallback | None = None,
) -> Calibration:
    """Calibrate an imagined cloud against a measured metric cloud (both in ``start``).

    ``image_hfov``: horizontal FoV (rad) of the first imagined image; ``camera_hfov``: the real
    camera's (rad), preferred for κ when given. ``method``: one of
    :func:`tadreamer.calibration.list_methods`. ``measured`` may be prepared once with
    :func:`prepare_measured` and reused across candidate videos. ``callback`` receives an
    :class:`~tadreamer.calibration.icp.IcpIteration` after every ICP iteration.

    Bad arguments raise ValidationError; degenerate data (too few points, low overlap, a nearly
    planar scene, scales at their bounds) come back as ``warnings`` in the result, records with a
    :class:`~tadreamer.calibration_record.WarningCode` (``result.must_not_use`` says whether one
    voids it). Runs single-threaded; deterministic for a given ``options.seed``, which the result
    records with the options.
    """
    started = time.perf_counter()
    strategy = get_method(method)
    options = options or CalibrationOptions()
    if not isinstance(options, CalibrationOptions):
        raise ValidationError(f"options must be CalibrationOptions, but got {type(options).__name__}")
    image_hfov = validate_hfov(image_hfov, "image_hfov")
    if camera_hfov is not None:
        camera_hfov = validate_hfov(camera_hfov, "camera_hfov")
    imagined_points = _start_points(imagined, "imagined")
    first_frame = _first_frame_mask(imagined, len(imagined_points))
    with threadpool_limits(1):
        prepared = (
            measured.for_options(options)
            if isinstance(measured, MeasuredCloud)
            else prepare_measured(_start_points(measured, "measured"), options)
        )
        warnings = _size_warnings(len(imagined_points), len(prepared), options.warnings.min_points)
        if min(len(imagined_points), len(prepared)) < MIN_SOLVABLE_POINTS:
            outcome = MethodOutcome(
                ScaledTransform.identity(), Stage1Result.unused(), np.ones(3), 0, False, (), 0.0, 0.0
            )
            return _result(strategy.name, outcome, math.nan, 0.0, math.nan, warnings, options, started)
        fit, fit_first = _fit_points(imagined_points, first_frame, options)
        problem = CalibrationProblem(fit, prepared, image_hfov, camera_hfov, options, first_frame=fit_first)
        outcome = strategy.solve(problem, callback)
        rmse, overlap, inlier, pairs = _quality(problem, outcome.transform)
        uncertainty = estimate_uncertainty(
            pairs, outcome.transform, prepared.points, prepared.extent, options, warned_axes(outcome.warnings)
        )
    warnings += list(outcome.warnings)
    warnings += _bound_warnings(outcome, options)
    warnings += _pose_warnings(outcome.transform, prepared.median_range, options)
    if overlap < options.warnings.min_overlap:
        warnings.append(
            CalibrationWarning(
                WarningCode.LOW_OVERLAP,
                f"only {100 * overlap:.0f}% of measured points lie within {inlier:.3g} m of the "
                f"calibrated imagined cloud (minimum {100 * options.warnings.min_overlap:.0f}%)",
            )
        )
    return _result(strategy.name, outcome, rmse, overlap, inlier, warnings, options, started, uncertainty)


def _result(
    name: str,
    outcome: MethodOutcome,
    rmse: float,
    overlap: float,
    inlier: float,
    warnings: list[CalibrationWarning],
    options: CalibrationOptions,
    started: float,
    uncertainty: MapUncertainty | None = None,
) -> Calibration:
    t = outcome.transform
    return Calibration(
        method=name,
        scale=t.scale,
        rotation=t.rotation,
        translation=t.translation,
        stage1=outcome.stage1,
        rmse=rmse,
        overlap=overlap,
        iterations=outcome.iterations,
        converged=outcome.converged,
        warnings=tuple(dict.fromkeys(warnings)),
        timing={
            "stage1_s": outcome.stage1_s,
            "stage2_s": outcome.stage2_s,
            "total_s": time.perf_counter() - started,
        },
        stage2_scale=outcome.stage2_scale,
        inlier_distance=inlier,
        options=options.to_dict(),
        seed=options.seed,
        uncertainty=uncertainty,
    )


def _quality(problem: CalibrationProblem, transform: ScaledTransform) -> tuple[float, float, float, PairSet]:
    """rmse, overlap and inlier distance at the final map, on sets drawn the same way for every
    method, and the pairs they come from (the stated bound is estimated on them)."""
    rng = generator(problem.options.seed, Stream.QUALITY)
    settings = IcpSettings.full(problem.options)
    finder = CorrespondenceFinder.for_round(
        problem.imagined, transform, problem.measured, settings, rng, problem.backward_targets
    )
    pairs = finder.find(transform)
    inlier = problem.measured.inlier_distance(problem.options)
    rmse = pairs.rmse if len(pairs.weights) else math.nan
    return rmse, pairs.overlap(inlier), inlier, pairs


def _fit_points(
    points: FloatArray, first_frame: NDArray[np.bool_] | None, options: CalibrationOptions
) -> tuple[FloatArray, NDArray[np.bool_] | None]:
    """The imagined points that take part in the fit: at most ``max_imagined_points``, seeded.

    With ``first_frame`` (the points of imagined frame 0) and ``options.first_frame_share`` > 0,
    that share of the sample comes from frame 0 (all of its points when there are too few, with
    the other frames' part shrunk to keep the share; a uniform sample when frame 0 has fewer than
    ``warnings.min_points``). Frame 0 looks from the sensor's viewpoint,
    so its points are what the measured cloud sees; the later frames see the same places from
    elsewhere, through their own pose and depth errors. Returns the points and which of them are
    frame 0's (None when unknown).
    """
    limit, share = options.max_imagined_points, options.first_frame_share
    keys = generator(options.seed, Stream.FIT).random(len(points))
    if first_frame is None or share <= 0.0 or first_frame.sum() < options.warnings.min_points:
        picked = np.arange(len(points))
        if len(points) > limit:
            picked = subsample(picked, limit, keys)
    else:
        first, others = np.flatnonzero(first_frame), np.flatnonzero(~first_frame)
        n_first = min(len(first), round(share * limit))
        n_others = 0 if share >= 1.0 else round(n_first * (1.0 - share) / share)
        n_others = min(len(others), n_others, limit - n_first)
        picked = np.sort(np.concatenate([subsample(first, n_first, keys), subsample(others, n_others, keys)]))
    return points[picked], None if first_frame is None else first_frame[picked]


def _first_frame_mask(cloud: PointCloud | ArrayLike, n: int) -> NDArray[np.bool_] | None:
    """Which points came from imagined frame 0 (a ``frame`` attribute), or None when unknown."""
    frame = cloud.attribute("frame") if isinstance(cloud, PointCloud) else None
    if frame is None:
        return None
    frame = np.asarray(frame).reshape(-1)
    if len(frame) != n or not np.issubdtype(frame.dtype, np.number):
        raise ValidationError(f"the imagined cloud's 'frame' attribute must hold {n} frame indices")
    return frame == 0


def _start_points(cloud: PointCloud | ArrayLike, what: str) -> FloatArray:
    if isinstance(cloud, PointCloud):
        if cloud.frame is not Frame.START:
            raise ValidationError(
                f"the {what} cloud must be in the 'start' frame, but it is in {cloud.frame}"
            )
        return cloud.points
    points = np.asarray(cloud, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValidationError(f"{what} points must have shape (N, 3), but got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValidationError(f"{what} points contain NaN or inf")
    return points


def _size_warnings(n_imagined: int, n_measured: int, minimum: int) -> list[CalibrationWarning]:
    out = []
    for what, n in (("imagined", n_imagined), ("measured", n_measured)):
        if n < minimum:
            out.append(
                CalibrationWarning(
                    WarningCode.TOO_FEW_POINTS, f"the {what} cloud has {n} points (fewer than {minimum})"
                )
            )
    if min(n_imagined, n_measured) < MIN_SOLVABLE_POINTS:
        out.append(
            CalibrationWarning(
                WarningCode.IDENTITY_RETURNED, "too few points to estimate anything; the map is the identity"
            )
        )
    return out


def _pose_warnings(
    transform: ScaledTransform, median_range: float, options: CalibrationOptions
) -> list[CalibrationWarning]:
    shift = float(np.linalg.norm(transform.translation))
    turn = math.degrees(rotation_angle(transform.rotation))
    limit = options.warnings.plausible_translation * median_range
    if shift <= limit and turn <= options.warnings.plausible_rotation_deg:
        return []
    return [
        CalibrationWarning(
            WarningCode.IMPLAUSIBLE_POSE,
            f"the map moves the imagined cloud by {shift:.2f} m and turns it by {turn:.1f}° "
            f"(limits {limit:.2f} m, {options.warnings.plausible_rotation_deg:g}°); the first frames should "
            "share the camera, so this alignment is probably wrong",
        )
    ]


def _bound_warnings(outcome: MethodOutcome, options: CalibrationOptions) -> list[CalibrationWarning]:
    lo, hi = options.scales.bounds
    lo1, hi1 = options.scales.stage2_bounds
    out = []
    for k, axis in enumerate("xyz"):
        s, s1 = float(outcome.transform.scale[k]), float(outcome.stage2_scale[k])
        if math.isclose(s, lo, rel_tol=1e-6) or math.isclose(s, hi, rel_tol=1e-6):
            out.append(
                CalibrationWarning(
                    WarningCode.SCALE_AT_BOUND,
                    f"the {axis} scale {s:.4g} sits at scale_bounds [{lo:g}, {hi:g}]",
                )
            )
        elif math.isclose(s1, lo1, rel_tol=1e-6) or math.isclose(s1, hi1, rel_tol=1e-6):
            out.append(
                CalibrationWarning(
                    WarningCode.SCALE_AT_BOUND,
                    f"stage 2 changed the {axis} scale by {s1:.4g}, at stage2_scale_bounds "
                    f"[{lo1:g}, {hi1:g}]",
                )
            )
    return out
