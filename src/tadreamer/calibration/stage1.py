"""Stage 1: κ from fields of view, a global scale search, then a κ-coupled scale-only ICP.

No rotation and no translation: the first imagined and measured frames share the camera
centre and orientation. The result S0 = diag(s_h, κ·s_h, s_v) starts stage 2.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tadreamer.calibration.correspondences import PairSet
from tadreamer.calibration.estimators import CoupledScaleEstimator
from tadreamer.calibration.fov import choose_kappa
from tadreamer.calibration.icp import IterationCallback, run_icp
from tadreamer.calibration.problem import CalibrationProblem, axis_spread_warning
from tadreamer.calibration.result import Stage1Result
from tadreamer.calibration.search import search_scale
from tadreamer.calibration.transform import ScaledTransform

__all__ = ["Stage1Outcome", "run_stage1"]


@dataclass(frozen=True, eq=False)
class Stage1Outcome:
    result: Stage1Result
    transform: ScaledTransform
    iterations: int
    converged: bool
    warnings: tuple[str, ...]
    seconds: float
    pairs: PairSet


def run_stage1(problem: CalibrationProblem, callback: IterationCallback | None = None) -> Stage1Outcome:
    """Estimate S0 for ``problem``."""
    start = time.perf_counter()
    options = problem.options
    warnings: list[str] = []
    # 1. κ = tan(Θ/2) / tan(hfov_img/2), Θ from the real camera when known
    choice = choose_kappa(
        problem.image_hfov, problem.camera_hfov, problem.measured.points, options.coverage_percentile
    )
    if choice.warning:
        warnings.append(choice.warning)
    # 2. global coarse-to-fine search over (s_h, s_v)
    found = search_scale(
        problem.imagined, problem.measured, problem.backward_targets, options, problem.rng, kappa=choice.kappa
    )
    if found.at_edge:
        lo, hi = options.search_range
        warnings.append(
            f"search-at-edge: the best initial scale {np.round(found.scale, 3).tolist()} lies at the edge of "
            f"the search range [{lo:g}, {hi:g}]; the true scale may lie outside (widen search_range)"
        )
    initial = ScaledTransform.from_scale(found.scale)
    visible = problem.measured.window.visible(initial.apply(problem.imagined))
    _, spread_warnings = axis_spread_warning(
        initial.apply(problem.imagined[visible]), options.stage1_observability_ratio, about_origin=True
    )
    warnings.extend(w.replace("poorly determined", "poorly determined in stage 1") for w in spread_warnings)
    # 3. scale-only trimmed ICP with s_y = κ·s_x
    lower, upper = problem.composite_bounds
    icp = run_icp(
        problem.imagined,
        problem.measured,
        CoupledScaleEstimator(choice.kappa, lower, upper),
        initial,
        options,
        problem.rng,
        problem.backward_targets,
        stage="stage1",
        callback=callback,
    )
    result = Stage1Result(choice.kappa, choice.source, icp.transform.scale, choice.theta, found.scale)
    return Stage1Outcome(
        result,
        icp.transform,
        icp.iterations,
        icp.converged,
        tuple(warnings),
        time.perf_counter() - start,
        icp.pairs,
    )
