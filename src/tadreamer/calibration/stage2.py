"""Stage 2: joint refinement of per-axis scales, rotation and translation by trimmed ICP.

Starts from stage 1's S0 (and its alternative starts, if any) or from any initial map.
Point-to-point ICP has a narrow scale basin, and stage 1's scale is biased when the imagined
cloud is also turned or shifted, so stage 2 first looks for the basin:

1. *Hypotheses*: from every start S0, a grid of short similarity ICPs (R, t and one common
   factor) from S0·(c_h, c_h, c_v) on small samples, all ranked by their objective (the first
   start gets ``hypothesis_grid``², the others ``alternative_grid``²).
2. *Screening*: the best ``hypothesis_keep`` distinct hypotheses are each refined on small
   samples (a warm-up round with one common factor on their axis ratios, then free per-axis
   scales, R and t) and scored on one evaluation sample drawn the same way for every candidate
   (:meth:`CalibrationProblem.evaluate`); the lowest trimmed objective wins (or, with
   ``stage2.select = "view"``, the lowest view error, :mod:`tadreamer.calibration.view`).
3. *Refinement* of the winner at full size: per-axis scales, R, t by trimmed ICP (alternating
   weighted Kabsch and per-axis closed-form line fits; ``stage2.refiner = "gauss-newton"``:
   Levenberg–Marquardt, which also models the range term ``correspondences.range_term``), and
   with ``stage2.first_frame_refinement`` once more on the first imagined frame alone. The
   result is never a map scored worse than a start it was given.

An axis along which the visible imagined points barely spread (``observability_ratio``) cannot
be told from a translation: it keeps its stage-1 scale, which was fitted with t = 0 as the
shared first camera demands, and the multi-start (which moves every axis) is skipped.
Scales stay within ``stage2_scale_bounds`` of the start they came from (and ``scale_bounds``).
Every ICP here minimises the trimmed data term plus the pose prior of ``stage2.pose_prior`` and
``stage2.rotation_prior`` (:class:`~tadreamer.calibration.estimators.PosePrior`; off by default,
see docs/calibration.md for why).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from tadreamer.calibration.correspondences import PairSet
from tadreamer.calibration.estimators import (
    AnisotropicSimilarityEstimator,
    Estimator,
    GaussNewtonEstimator,
    IsotropicSimilarityEstimator,
    PosePrior,
)
from tadreamer.calibration.icp import IcpResult, IterationCallback, run_icp
from tadreamer.calibration.observability import pair_information, weak_scale_axes
from tadreamer.calibration.options import Stage2Options
from tadreamer.calibration.problem import CalibrationProblem, axis_spread_warning
from tadreamer.calibration.settings import IcpSettings
from tadreamer.calibration_record import CalibrationWarning
from tadreamer.frames import FloatArray
from tadreamer.scaled_transform import ScaledTransform

__all__ = ["Stage2Outcome", "pose_prior", "run_stage2"]

#: Two hypotheses whose scales differ by less than this (max |Δ log s|) are the same basin.
_SAME_BASIN = 0.02


@dataclass(frozen=True, eq=False)
class Stage2Outcome:
    """The refined map, S1 relative to the start it came from (``initial``), bookkeeping."""

    transform: ScaledTransform
    initial: ScaledTransform  # the stage-2 start (S0) the winning candidate came from
    stage2_scale: FloatArray  # S1 = composite / initial scale
    iterations: int
    converged: bool
    warnings: tuple[CalibrationWarning, ...]
    seconds: float
    pairs: PairSet
    lower: FloatArray
    upper: FloatArray
    candidates: int = 1


@dataclass(frozen=True, eq=False)
class _Candidate:
    transform: ScaledTransform
    start: int  # index of the stage-2 start it came from
    objective: float


def pose_prior(options: Stage2Options, median_range: float) -> PosePrior:
    """The identity-centred pose prior: ``pose_prior`` on the camera shift, ``rotation_prior`` on
    the chord of a turn at the measured cloud's median range (see :class:`PosePrior`)."""
    ell = max(median_range, 1e-3)
    return PosePrior(options.pose_prior, options.rotation_prior * ell**2)


def run_stage2(
    problem: CalibrationProblem,
    initial: ScaledTransform | Sequence[ScaledTransform],
    callback: IterationCallback | None = None,
) -> Stage2Outcome:
    """Refine ``initial`` (one start or several, best first; their scales are S0) into R, t and
    S* = S1·S0."""
    started = time.perf_counter()
    options = problem.options.stage2
    starts = [initial] if isinstance(initial, ScaledTransform) else list(initial)
    bounds = [_bounds(problem, s) for s in starts]
    prior = pose_prior(options, problem.measured.median_range)
    mapped = starts[0].apply(problem.imagined)
    visible = problem.measured.window.visible(mapped)
    locked, warnings = axis_spread_warning(mapped[visible], options.observability_ratio, about_origin=False)
    pairs = problem.finder(starts[0]).find(starts[0])
    if len(pairs.weights) >= 10:
        information = pair_information(pairs, starts[0], problem.measured.extent)
        weak, weak_warnings = weak_scale_axes(information, options.information_ratio)
        warnings += [w for w, k in zip(weak_warnings, np.flatnonzero(weak), strict=True) if not locked[k]]
        locked = locked | weak
    iterations = 0
    if locked.any():
        winner, warm = _Candidate(starts[0], 0, np.inf), False
    else:
        candidates = _hypotheses(problem, starts, bounds, prior, callback)
        winner, warm = candidates[0], True
        if len(candidates) > 1:
            screened = []
            for c in candidates:
                refined, used = _refine(problem, c.transform, bounds[c.start], prior, locked, callback)
                iterations += used
                screened.append(_Candidate(refined, c.start, np.inf))
            scores = _scores(problem, [c.transform for c in screened], prior)
            winner, warm = screened[int(np.argmin(scores))], False
    lower, upper = bounds[winner.start]
    polish_from = winner.transform
    if warm:
        full = IcpSettings.full(problem.options, rounds=1)
        warmed = _warm_up(problem, polish_from, (lower, upper), prior, full, "stage2-warmup", callback)
        polish_from, iterations = warmed.transform, iterations + warmed.iterations
    icp = run_icp(
        problem.imagined,
        problem.measured,
        _refiner(options, lower, upper, locked, prior),
        polish_from,
        IcpSettings.refinement(problem.options),
        problem.rng,
        problem.measured_sample(options.refine_points),
        stage="stage2",
        callback=callback,
    )
    start_used = starts[winner.start]
    iterations += icp.iterations
    # the refined map and, with a first frame, the same refined once more on frame 0 alone; a
    # locked axis stays locked in both (freeing it lets the shift trade against that scale: on a
    # ground-only view z then runs to its bound while the view error stays as low)
    finals = [icp.transform]
    if options.first_frame_refinement and _has_first_frame(problem):
        first = _refine_first_frame(problem, icp.transform, (lower, upper), locked, prior, callback)
        finals.append(first.transform)
        iterations += first.iterations
    # the lowest score wins (``stage2.select``), and never a map rated worse than a start it was
    # given (from an already right start the trimmed objective is flat: noise-level moves)
    scores = _scores(problem, finals + starts, prior)
    best = int(np.argmin(scores))
    if best >= len(finals):
        final = start_used = starts[best - len(finals)]
    else:
        final = finals[best]
    return Stage2Outcome(
        final,
        start_used,
        final.scale / start_used.scale,
        iterations,
        icp.converged,
        tuple(replace(w, message=w.message + " (kept at its stage-1 value)") for w in warnings),
        time.perf_counter() - started,
        icp.pairs,
        lower,
        upper,
    )


def _scores(
    problem: CalibrationProblem, transforms: Sequence[ScaledTransform], prior: PosePrior
) -> FloatArray:
    """How stage 2 ranks candidate maps (``stage2.select``): their view errors (compared with
    each other), or the trimmed objective plus the prior; lower is better."""
    if problem.options.stage2.select == "view":
        return problem.view_errors(transforms)
    return np.array([problem.evaluate(t, prior.penalty(t)) for t in transforms])


def _has_first_frame(problem: CalibrationProblem) -> bool:
    first = problem.first_frame
    return first is not None and int(first.sum()) >= problem.options.warnings.min_points and not first.all()


def _refine_first_frame(
    problem: CalibrationProblem,
    start: ScaledTransform,
    bounds: tuple[FloatArray, FloatArray],
    locked: NDArray[np.bool_],
    prior: PosePrior,
    callback: IterationCallback | None,
) -> IcpResult:
    """The final refinement once more from ``start``, on the first imagined frame's points alone.

    Frame 0 looks from the sensor's viewpoint: it shows what the sensor saw, through one depth
    map, where the other frames add their own pose and depth errors (the fused cloud is layered
    where several frames saw the same ground). Started from the fused result it stays in that
    basin; the view error then says which map agrees with the sensor.
    """
    assert problem.first_frame is not None
    lower, upper = bounds
    return run_icp(
        problem.imagined[problem.first_frame],
        problem.measured,
        _refiner(problem.options.stage2, lower, upper, locked, prior),
        start,
        IcpSettings.refinement(problem.options),
        problem.rng,
        problem.measured_sample(problem.options.stage2.refine_points),
        stage="stage2-first-frame",
        callback=callback,
    )


def _refiner(
    options: Stage2Options, lower: FloatArray, upper: FloatArray, locked: NDArray[np.bool_], prior: PosePrior
) -> Estimator:
    """The final refinement's estimator (``stage2.refiner``)."""
    if options.refiner == "block":
        return AnisotropicSimilarityEstimator(lower, upper, locked, prior=prior)
    return GaussNewtonEstimator(lower, upper, locked, prior=prior)


def _bounds(problem: CalibrationProblem, start: ScaledTransform) -> tuple[FloatArray, FloatArray]:
    lo_c, hi_c = problem.composite_bounds
    lo_1, hi_1 = problem.options.scales.stage2_bounds
    return np.maximum(lo_c, start.scale * lo_1), np.minimum(hi_c, start.scale * hi_1)


def _warm_up(
    problem: CalibrationProblem,
    start: ScaledTransform,
    bounds: tuple[FloatArray, FloatArray],
    prior: PosePrior,
    settings: IcpSettings,
    stage: str,
    callback: IterationCallback | None,
) -> IcpResult:
    """An ICP run (one round in ``settings``) with R, t and one common factor on ``start``'s
    axis ratios: it brings a similarity hypothesis close before the per-axis scales are freed."""
    lower, upper = bounds
    return run_icp(
        problem.imagined,
        problem.measured,
        IsotropicSimilarityEstimator(lower, upper, shape=start.scale, prior=prior),
        start,
        settings,
        problem.rng,
        problem.backward_targets,
        stage=stage,
        callback=callback,
    )


def _refine(
    problem: CalibrationProblem,
    start: ScaledTransform,
    bounds: tuple[FloatArray, FloatArray],
    prior: PosePrior,
    locked: NDArray[np.bool_],
    callback: IterationCallback | None,
) -> tuple[ScaledTransform, int]:
    """Screening: a warm-up round (one common factor on ``start``'s axis ratios) then one round
    of free per-axis ICP, on the screening sample sizes."""
    settings = IcpSettings.screening(problem.options)
    lower, upper = bounds
    warm = _warm_up(problem, start, bounds, prior, settings, "stage2-screen-warmup", callback)
    free = run_icp(
        problem.imagined,
        problem.measured,
        AnisotropicSimilarityEstimator(lower, upper, locked, prior=prior),
        warm.transform,
        settings,
        problem.rng,
        problem.backward_targets,
        stage="stage2-screen",
        callback=callback,
    )
    return free.transform, warm.iterations + free.iterations


def _hypotheses(
    problem: CalibrationProblem,
    starts: list[ScaledTransform],
    bounds: list[tuple[FloatArray, FloatArray]],
    prior: PosePrior,
    callback: IterationCallback | None,
) -> list[_Candidate]:
    """Multi-start: short similarity ICPs from S0 · (c_h, c_h, c_v) on small samples for every
    start S0, ranked by objective; the best ``hypothesis_keep`` distinct results.

    The scale basin of point-to-point ICP is narrow (about ±10 %), while stage 1's scale-only
    fit is biased when the imagined cloud is also rotated or shifted. Rotation and translation
    basins are wide, so a short R, t, c fit from each of a grid of scale ratios finds the basin.
    """
    options = problem.options.stage2
    n = options.hypothesis_grid
    if n <= 1:
        return [_Candidate(s, i, np.inf) for i, s in enumerate(starts[:1])]
    small = IcpSettings.hypothesis(problem.options)
    targets = problem.backward_targets[: options.hypothesis_points]
    pool = problem.imagined_sample(16 * options.hypothesis_points)
    ranked: list[_Candidate] = []
    for index, (start, (lower, upper)) in enumerate(zip(starts, bounds, strict=True)):
        m = n if index == 0 else min(n, options.alternative_grid)  # the runners-up get a coarser grid
        log_range = np.log(options.hypothesis_range)
        factors = np.exp(np.linspace(-log_range, log_range, m)) if m > 1 else np.ones(1)
        for c_h in factors:
            for c_v in factors:
                scale = np.clip(start.scale * np.array([c_h, c_h, c_v]), lower, upper)
                result = run_icp(
                    pool,
                    problem.measured,
                    IsotropicSimilarityEstimator(lower, upper, shape=scale, prior=prior),
                    ScaledTransform(scale, start.rotation, start.translation),
                    small,
                    problem.rng,
                    targets,
                    stage="stage2-hypotheses",
                    callback=callback,
                )
                ranked.append(_Candidate(result.transform, index, result.objective))
    ranked.sort(key=lambda c: c.objective)
    kept: list[_Candidate] = []
    for candidate in ranked:
        if all(
            np.max(np.abs(np.log(candidate.transform.scale / k.transform.scale))) > _SAME_BASIN for k in kept
        ):
            kept.append(candidate)
        if len(kept) >= options.hypothesis_keep:
            break
    return kept
