"""Stage 2: joint refinement of per-axis scales, rotation and translation by trimmed ICP.

Starts from stage 1's S0 (or any initial map). A warm-up round first finds R, t and one common
factor on S0's axis ratios (a well-conditioned 7-parameter fit that absorbs the rotation and
translation stage 1 cannot model); then s_x, s_y, s_z move independently within
``stage2_scale_bounds`` of their start (and within ``scale_bounds``). An axis along which the
visible imagined points barely spread cannot be told apart from a translation; it keeps its
starting scale and the result carries a warning.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from tadreamer.calibration.correspondences import PairSet
from tadreamer.calibration.estimators import AnisotropicSimilarityEstimator, IsotropicSimilarityEstimator
from tadreamer.calibration.icp import IterationCallback, run_icp
from tadreamer.calibration.problem import CalibrationProblem, axis_spread_warning
from tadreamer.calibration.transform import ScaledTransform
from tadreamer.frames import FloatArray

__all__ = ["Stage2Outcome", "run_stage2"]


@dataclass(frozen=True, eq=False)
class Stage2Outcome:
    transform: ScaledTransform
    stage2_scale: FloatArray  # S1 = composite / initial scale
    iterations: int
    converged: bool
    warnings: tuple[str, ...]
    seconds: float
    pairs: PairSet
    lower: FloatArray
    upper: FloatArray


def run_stage2(
    problem: CalibrationProblem, initial: ScaledTransform, callback: IterationCallback | None = None
) -> Stage2Outcome:
    """Refine ``initial`` (its scale is S0) into R, t and S* = S1·S0."""
    start = time.perf_counter()
    options = problem.options
    lo_c, hi_c = problem.composite_bounds
    lo_1, hi_1 = options.stage2_scale_bounds
    lower = np.maximum(lo_c, initial.scale * lo_1)
    upper = np.minimum(hi_c, initial.scale * hi_1)
    mapped = initial.apply(problem.imagined)
    visible = problem.measured.window.visible(mapped)
    locked, warnings = axis_spread_warning(mapped[visible], options.observability_ratio, about_origin=False)
    start_map, warm_iterations = initial, 0
    if not locked.any():  # the multi-start and warm-up would move a locked axis too
        best = _best_hypothesis(problem, initial, lower, upper)
        warm = run_icp(
            problem.imagined,
            problem.measured,
            IsotropicSimilarityEstimator(lower, upper, shape=best.scale),
            best,
            options,
            problem.rng,
            problem.backward_targets,
            stage="stage2-warmup",
            rounds=1,
            callback=callback,
        )
        start_map, warm_iterations = warm.transform, warm.iterations
    icp = run_icp(
        problem.imagined,
        problem.measured,
        AnisotropicSimilarityEstimator(lower, upper, locked),
        start_map,
        options,
        problem.rng,
        problem.backward_targets,
        stage="stage2",
        callback=callback,
    )
    return Stage2Outcome(
        icp.transform,
        icp.transform.scale / initial.scale,
        warm_iterations + icp.iterations,
        icp.converged,
        tuple(w + " (kept at its stage-1 value)" for w in warnings),
        time.perf_counter() - start,
        icp.pairs,
        lower,
        upper,
    )


def _best_hypothesis(
    problem: CalibrationProblem, initial: ScaledTransform, lower: FloatArray, upper: FloatArray
) -> ScaledTransform:
    """Multi-start: short similarity ICPs from S0 · (c_h, c_h, c_v) on small samples; best objective wins.

    The scale basin of point-to-point ICP is narrow (about ±10 %), while stage 1's scale-only
    fit is biased when the imagined cloud is also rotated or shifted. Rotation and translation
    basins are wide, so a short R, t, c fit from each of a grid of scale ratios finds the basin.
    """
    options = problem.options
    n = options.hypothesis_grid
    if n <= 1:
        return initial
    small = dataclasses.replace(
        options,
        icp_points=options.hypothesis_points,
        tree_points=4 * options.hypothesis_points,
        criteria=dataclasses.replace(options.criteria, max_iterations=options.hypothesis_iterations),
    )
    targets = problem.backward_targets[: options.hypothesis_points]
    pool = problem.imagined_sample(16 * options.hypothesis_points)
    factors = np.exp(np.linspace(-np.log(options.hypothesis_range), np.log(options.hypothesis_range), n))
    best, best_objective = initial, np.inf
    for c_h in factors:
        for c_v in factors:
            scale = np.clip(initial.scale * np.array([c_h, c_h, c_v]), lower, upper)
            start = ScaledTransform.from_scale(scale)
            result = run_icp(
                pool,
                problem.measured,
                IsotropicSimilarityEstimator(lower, upper, shape=scale),
                start,
                small,
                problem.rng,
                targets,
                stage="stage2-hypotheses",
                rounds=1,
            )
            objective = result.pairs.objective
            if objective < best_objective:
                best, best_objective = result.transform, objective
    return best
