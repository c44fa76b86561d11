"""Stage 1: κ from fields of view, a global scale search, then a κ-coupled scale-only ICP.

No translation, and the orientation the paper assumes: the first imagined and measured frames
share the camera centre and orientation. The result S0 = diag(s_h, κ·s_h, s_v) starts stage 2.

Levelling (``options.levelling``): when the dominant planes of the two clouds (usually the
ground) show the imagined cloud tilted by more than ``levelling.min_deg``, the same search and
ICP also run under the rotation that levels it (:mod:`tadreamer.calibration.levelling`;
optionally turned about the plane normal by each of ``levelling.turns_deg``). Under a tilt the scale-only
fit is biased, and a biased S0 sends stage 2 into a wrong basin. Every run is scored on one
evaluation sample (:meth:`CalibrationProblem.evaluate`): the best is S0, the others are handed
to stage 2 as ``alternatives``. With ``search.basins`` > 1 the runners-up of each search are
refined and handed on too.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from tadreamer.calibration.correspondences import PairSet
from tadreamer.calibration.estimators import CoupledScaleEstimator
from tadreamer.calibration.fov import choose_kappa
from tadreamer.calibration.icp import IcpResult, IterationCallback, run_icp
from tadreamer.calibration.levelling import PlanePair, find_plane_pair
from tadreamer.calibration.options import CalibrationOptions
from tadreamer.calibration.problem import CalibrationProblem, axis_spread_warning
from tadreamer.calibration.result import Stage1Result
from tadreamer.calibration.search import ScaleSearch, search_scale
from tadreamer.calibration.seeds import Stream, generator
from tadreamer.calibration.settings import IcpSettings
from tadreamer.calibration_record import CalibrationWarning, WarningCode
from tadreamer.scaled_transform import ScaledTransform, rotation_angle

__all__ = ["SAME_BASIN", "Stage1Outcome", "run_stage1"]

#: Two scale estimates closer than this (max |Δ log s| over the axes) are the same basin.
SAME_BASIN = 0.05


@dataclass(frozen=True, eq=False)
class Stage1Outcome:
    result: Stage1Result
    transform: ScaledTransform
    iterations: int
    converged: bool
    warnings: tuple[CalibrationWarning, ...]
    seconds: float
    pairs: PairSet
    alternatives: tuple[ScaledTransform, ...] = ()


def run_stage1(
    problem: CalibrationProblem, callback: IterationCallback | None = None, *, final: bool = True
) -> Stage1Outcome:
    """Estimate S0 for ``problem`` (and alternative starts for stage 2).

    ``final=False`` when stage 2 follows: the scale-only ICPs then run one round on the
    screening sample sizes (stage 2 refines everything anyway), which saves most of the time.
    """
    start = time.perf_counter()
    options = problem.options
    settings = IcpSettings.full(options) if final else IcpSettings.screening(options)
    warnings: list[CalibrationWarning] = []
    # 1. κ = tan(Θ/2) / tan(hfov_img/2), Θ from the real camera when known
    choice = choose_kappa(
        problem.image_hfov, problem.camera_hfov, problem.measured.points, options.coverage_percentile
    )
    if choice.warning:
        warnings.append(choice.warning)
    # 2. the orientations to try: the paper's (none) and, when the dominant planes show the
    #    imagined cloud tilted, the levelling rotation and turns of it about the plane normal
    orientations = _orientations(problem)
    # 3. per orientation: a global coarse-to-fine search over (s_h, s_v), then a scale-only
    #    trimmed ICP with s_y = κ·s_x from its best basin (and from the runners-up)
    runs = [
        run
        for level, turn in orientations
        for run in _fit_orientation(problem, choice.kappa, level, turn, settings, callback)
    ]
    # 4. the best run on one common evaluation sample is S0
    order = sorted(range(len(runs)), key=lambda i: runs[i].score)
    best = runs[order[0]]
    # 5. what the result cannot vouch for: a search at its range's edge, a flat axis
    warnings += _search_edge_warnings(best.search, options)
    warnings += _spread_warnings(problem, best.icp.transform)
    # 6. the other runs' distinct maps are alternative starts for stage 2
    alternatives: list[ScaledTransform] = []
    for i in order[1:]:
        transform = runs[i].icp.transform
        if all(_distinct(transform, k) for k in (best.icp.transform, *alternatives)):
            alternatives.append(transform)
    icp, found = best.icp, best.search
    result = Stage1Result(
        choice.kappa, choice.source, icp.transform.scale, choice.theta, found.scale, icp.transform.rotation
    )
    return Stage1Outcome(
        result,
        icp.transform,
        sum(run.icp.iterations for run in runs),
        icp.converged,
        tuple(warnings),
        time.perf_counter() - start,
        icp.pairs,
        tuple(alternatives),
    )


@dataclass(frozen=True, eq=False)
class _Run:
    """One stage-1 fit: its score on the evaluation sample, the ICP, the search it started from."""

    score: float
    icp: IcpResult
    search: ScaleSearch


def _orientations(problem: CalibrationProblem) -> list[tuple[PlanePair | None, float]]:
    """(plane pair, turn in rad) per orientation: (None, 0) is the paper's (no rotation)."""
    levelling = problem.options.levelling
    orientations: list[tuple[PlanePair | None, float]] = [(None, 0.0)]
    if not levelling.enabled:
        return orientations
    rng = generator(problem.options.seed, Stream.LEVELLING)
    pair = find_plane_pair(problem.imagined, problem.measured, problem.options, rng)
    if pair is not None and math.degrees(rotation_angle(pair.rotation(np.ones(3)))) > levelling.min_deg:
        orientations += [(pair, math.radians(turn)) for turn in levelling.turns_deg]
    return orientations


def _fit_orientation(
    problem: CalibrationProblem,
    kappa: float,
    level: PlanePair | None,
    turn: float,
    settings: IcpSettings,
    callback: IterationCallback | None,
) -> list[_Run]:
    """The global search under one orientation, then a κ-coupled scale-only ICP from its best
    basin (and from each runner-up basin)."""
    lower, upper = problem.composite_bounds
    found = search_scale(
        problem.imagined,
        problem.measured,
        problem.backward_targets,
        problem.options,
        problem.rng,
        kappa=kappa,
        basins=problem.options.search.basins,
        rotation=None if level is None else level.rotation(np.ones(3), turn),
    )
    runs = []
    for scale in (found.scale, *found.alternatives):
        rotation = np.eye(3) if level is None else level.rotation(scale, turn)
        icp = run_icp(
            problem.imagined,
            problem.measured,
            CoupledScaleEstimator(kappa, lower, upper, rotation),
            ScaledTransform(scale, rotation, np.zeros(3)),
            settings,
            problem.rng,
            problem.backward_targets,
            stage="stage1",
            callback=callback,
        )
        runs.append(_Run(problem.evaluate(icp.transform), icp, found))
    return runs


def _search_edge_warnings(found: ScaleSearch, options: CalibrationOptions) -> list[CalibrationWarning]:
    if not found.at_edge:
        return []
    lo, hi = options.search.scale_range
    return [
        CalibrationWarning(
            WarningCode.SEARCH_AT_EDGE,
            f"the best initial scale {np.round(found.scale, 3).tolist()} lies at the edge of "
            f"the search range [{lo:g}, {hi:g}]; the true scale may lie outside (widen search_range)",
        )
    ]


def _spread_warnings(problem: CalibrationProblem, transform: ScaledTransform) -> list[CalibrationWarning]:
    """unobservable-axis warnings for the visible imagined points at ``transform`` (about the
    origin: stage 1 fits no translation)."""
    visible = problem.measured.window.visible(transform.apply(problem.imagined))
    ratio = problem.options.warnings.stage1_observability_ratio
    _, found = axis_spread_warning(transform.apply(problem.imagined[visible]), ratio, about_origin=True)
    return [
        replace(w, message=w.message.replace("poorly determined", "poorly determined in stage 1"))
        for w in found
    ]


def _distinct(a: ScaledTransform, b: ScaledTransform) -> bool:
    """Different basins: the scales differ by more than :data:`SAME_BASIN` or the turns by > 1°."""
    if np.max(np.abs(np.log(a.scale / b.scale))) > SAME_BASIN:
        return True
    return math.degrees(rotation_angle(a.rotation @ b.rotation.T)) > 1.0
