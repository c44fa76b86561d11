"""One piece of the mission → its timed motions (a B-spline, or several where it must stop).

Take-off and landing are vertical minimum-jerk moves. A rolling or flying piece follows its
collision-free guide path: a B-spline is optimised along it (preconditioned L-BFGS, time
re-allocated to the limits), first with the configured weights, then once more in the
``[planner.fallback]`` round; an accepted curve passes the hard checks (:mod:`.checks`). When
neither round gives one, the guide is split at the interior vertex nearest the violation and
each half is fitted alone, at rest at the split, where the robot stops and turns in place. A
single straight leg is always accepted: its control points are collinear (κ = 0) on the
checked leg.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tadreamer.frames import FloatArray
from tadreamer.planning.bspline import UniformBSpline
from tadreamer.planning.checks import violation
from tadreamer.planning.config import CostWeights, RobotConfig, StoppingCriteria
from tadreamer.planning.mapping import PlanningMap
from tadreamer.planning.optimizer import PieceProblem, fit_terrain_height, optimize_piece
from tadreamer.planning.profiles import RestToRest, rest_to_rest
from tadreamer.planning.segments import Piece, PieceKind, guide_path
from tadreamer.planning.timing import allocate, arc_to_parameter, initial_control_points, limit_ratio
from tadreamer.planning.warm import warm_guide
from tadreamer.types import Mode

__all__ = ["DWELL_S", "FitContext", "GuideSpan", "Motion", "PieceFit", "fit_piece", "optimisation_rounds"]

Motion = UniformBSpline | RestToRest

#: Seconds a robot dwells where a rolling piece has no length (e.g. landing then taking off again).
DWELL_S = 0.5


@dataclass(frozen=True, eq=False)
class PieceFit:
    """One timed motion of a piece and the references it carries (``refs`` indexes the piece's);
    ``params`` (R,) are their knot-unit spline parameters; ``how`` "smooth" or "straight"."""

    motion: Motion
    params: FloatArray
    iterations: int
    refs: tuple[int, ...] = ()
    how: str = "smooth"


@dataclass(frozen=True, eq=False)
class FitContext:
    """What every fit of one piece shares: the map, the piece, the robot, and the stage clock
    (seconds per planning stage, summed over the plan; the fit adds to it)."""

    world: PlanningMap
    piece: Piece
    robot: RobotConfig
    stage: dict[str, float]

    @property
    def mode(self) -> Mode:
        return self.piece.mode


@dataclass(frozen=True, eq=False)
class GuideSpan:
    """A stretch of a piece's guide path: the polyline ``poly`` (K, 3) m, the arc lengths
    ``ref_arc`` (R,) m along it of the references it carries, and their indices ``ref_ids`` (R,)
    into the piece's references."""

    poly: FloatArray
    ref_arc: FloatArray
    ref_ids: NDArray[np.int64]

    @property
    def length(self) -> float:
        """Arc length (m) of the polyline."""
        return float(np.sum(np.linalg.norm(np.diff(self.poly, axis=0), axis=1)))

    def split_near(self, where: float) -> tuple[GuideSpan, GuideSpan]:
        """The two halves at the interior vertex nearest arc length ``where`` (m); a reference
        on the split vertex itself belongs to neither (the robot stops there)."""
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.poly, axis=0), axis=1))])
        k = 1 + int(np.argmin(np.abs(arc[1:-1] - where)))
        first = self.ref_arc < arc[k] - 1e-9
        second = self.ref_arc > arc[k] + 1e-9
        return (
            GuideSpan(self.poly[: k + 1], self.ref_arc[first], self.ref_ids[first]),
            GuideSpan(self.poly[k:], self.ref_arc[second] - arc[k], self.ref_ids[second]),
        )


def fit_piece(
    world: PlanningMap,
    piece: Piece,
    robot: RobotConfig,
    stage: dict[str, float],
    warnings: list[str],
    warm: FloatArray | None = None,
) -> list[PieceFit]:
    """Motions of one piece, in order (more than one where the piece had to stop at a corner);
    a warning is added when it does. ``warm`` (M, 3): a previous plan's samples of the piece's
    mode in the map's frame, the guide where it still fits (:mod:`.warm`), else the search's."""
    if piece.kind is PieceKind.TAKEOFF:
        climb = rest_to_rest(piece.start, piece.end, robot.takeoff.speed, robot.air.max_acceleration)
        return [PieceFit(climb, np.zeros(0), 0)]
    if piece.kind is PieceKind.LAND:
        descent = rest_to_rest(piece.start, piece.end, robot.landing.speed, robot.air.max_acceleration)
        return [PieceFit(descent, np.zeros(0), 0)]
    t0 = time.perf_counter()
    guide = None if warm is None else warm_guide(world, piece, robot, warm)
    poly, ref_arc = guide if guide is not None else guide_path(world, piece, robot)
    stage["search_s"] += time.perf_counter() - t0
    span = GuideSpan(poly, ref_arc, np.arange(len(piece.references)))
    if span.length < 1e-3:
        return [PieceFit(RestToRest(piece.start, piece.end, DWELL_S), np.zeros(0), 0)]
    fits = _fit_guide(FitContext(world, piece, robot, stage), span)
    if len(fits) > 1:
        warnings.append(
            f"segment {piece.segment} ({piece.mode.value}): no smooth curve met every limit; it stops "
            f"and turns in place at {len(fits) - 1} corner(s) of its collision-free guide path"
        )
    return fits


def _fit_guide(ctx: FitContext, span: GuideSpan) -> list[PieceFit]:
    """Smooth B-spline along ``span`` through its references, else split (module docstring)."""
    if len(span.poly) == 2:
        return [_straight(ctx, span)]
    result, where = _smooth(ctx, span)
    if result is not None:
        return [result]
    first, second = span.split_near(where)
    # a half between repeated vertices has no length (nothing to fit; its time allocation divided
    # by zero): the robot stops at the split all the same. Each half has fewer vertices, so this ends.
    return [fit for half in (first, second) if half.length > 1e-9 for fit in _fit_guide(ctx, half)]


def optimisation_rounds(robot: RobotConfig) -> tuple[tuple[CostWeights, StoppingCriteria], ...]:
    """(weights, stopping) of each optimisation round; each round is more conservative."""
    opts = robot.planner
    w0, stop, fb = opts.weights, opts.stopping, opts.fallback
    longer = dataclasses.replace(stop, max_iterations=fb.iterations_factor * stop.max_iterations)
    stronger = dataclasses.replace(
        w0, clearance=w0.clearance * fb.clearance_factor, curvature=w0.curvature * fb.curvature_factor
    )
    return ((w0, stop), (stronger, longer))


def _smooth(ctx: FitContext, span: GuideSpan) -> tuple[PieceFit | None, float]:
    """The optimised curve if one round meets every hard check, else None and the arc length
    (m along the guide) of the worst violation."""
    world, piece, robot = ctx.world, ctx.piece, ctx.robot
    refs = piece.references[span.ref_ids] if len(span.ref_ids) else np.zeros((0, 3))
    iterations = 0
    where = 0.5 * span.length
    worst = -np.inf
    for weights, stopping in optimisation_rounds(robot):
        t1 = time.perf_counter()
        spline, params, n_iter = _optimise(ctx, span, refs, weights, stopping)
        iterations += n_iter
        ctx.stage["optimize_s"] += time.perf_counter() - t1
        t2 = time.perf_counter()
        found = violation(world, spline, piece.mode, robot)
        ctx.stage["check_s"] += time.perf_counter() - t2
        if found is None:
            return PieceFit(spline, params, iterations, tuple(int(i) for i in span.ref_ids)), 0.0
        t_bad, badness = found
        if badness > worst:
            worst = badness
            P, _, _ = spline.evaluate(np.array([t_bad]))
            where = float(_arc_of(span.poly, P[0]))
    return None, where


def _optimise(
    ctx: FitContext, span: GuideSpan, refs: FloatArray, weights: CostWeights, stopping: StoppingCriteria
) -> tuple[UniformBSpline, FloatArray, int]:
    """One optimisation round: allocate time at the nominal pace, place the control points
    along the guide, optimise, re-allocate time where a limit is exceeded (up to
    ``max_reallocations`` times), then stretch time to meet the limits. Returns the curve, the
    references' spline parameters and the L-BFGS iterations used."""
    world, mode, robot = ctx.world, ctx.mode, ctx.robot
    lim = robot.ground if mode is Mode.GROUND else robot.air
    opts = robot.planner
    r = dataclasses.replace(robot, planner=dataclasses.replace(opts, weights=weights))
    frac = opts.nominal_speed_fraction
    n, dt, pt, ps = allocate(
        span.length, frac * lim.max_speed, frac * lim.max_acceleration, opts.knot_interval
    )
    Q = initial_control_points(span.poly, n, (pt, ps))
    if mode is Mode.GROUND:
        Q = _on_terrain(world, Q, robot)
    params = arc_to_parameter(span.ref_arc, n, (pt, ps))
    iterations = 0
    for _ in range(opts.max_reallocations + 1):
        problem = PieceProblem(mode, Q, dt, refs, params, world, r, opts.cost_samples_per_knot)
        res = optimize_piece(problem, stopping)
        iterations += res.iterations
        Q = res.control_points
        ratio = limit_ratio(UniformBSpline(Q, dt), mode, robot)
        if ratio <= 1.0:
            break
        dt *= ratio * 1.02
    return _meet_limits(UniformBSpline(Q, dt), mode, robot), params, iterations


def _straight(ctx: FitContext, span: GuideSpan) -> PieceFit:
    """Rest-to-rest motion along one straight guide leg (2, 3): collinear control points at a
    trapezoidal pace (κ = 0, on the checked leg), ground height fitted to the terrain."""
    t1 = time.perf_counter()
    world, mode, robot = ctx.world, ctx.mode, ctx.robot
    lim = robot.ground if mode is Mode.GROUND else robot.air
    leg = span.poly
    length = float(np.linalg.norm(leg[1] - leg[0]))
    n, dt, pt, ps = allocate(length, lim.max_speed, lim.max_acceleration, robot.planner.knot_interval)
    Q = initial_control_points(leg, n, (pt, ps))
    if mode is Mode.GROUND:
        Q = fit_terrain_height(_on_terrain(world, Q, robot), dt, world, robot)
    spline = _meet_limits(UniformBSpline(Q, dt), mode, robot)
    ctx.stage["optimize_s"] += time.perf_counter() - t1
    params = arc_to_parameter(span.ref_arc, n, (pt, ps))
    return PieceFit(spline, params, 0, tuple(int(i) for i in span.ref_ids), "straight")


def _meet_limits(spline: UniformBSpline, mode: Mode, robot: RobotConfig) -> UniformBSpline:
    """Stretch time so speed, acceleration and (ground) yaw rate are within the limits."""
    ratio = limit_ratio(spline, mode, robot, samples_per_knot=16)
    if ratio > 1.0:
        return UniformBSpline(spline.control_points, spline.interval * ratio * 1.001)
    return spline


def _arc_of(poly: FloatArray, point: FloatArray) -> float:
    """Arc length (m) along ``poly`` of its point nearest ``point``."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    L2 = np.maximum(np.sum(d * d, axis=1), 1e-18)
    t = np.clip(np.sum((point[None] - a) * d, axis=1) / L2, 0.0, 1.0)
    dist = np.linalg.norm(a + t[:, None] * d - point[None], axis=1)
    k = int(np.argmin(dist))
    seg = np.sqrt(L2)
    return float(np.sum(seg[:k]) + t[k] * seg[k])


def _on_terrain(world: PlanningMap, Q: FloatArray, robot: RobotConfig) -> FloatArray:
    """Control points (n, 3) with z at the terrain height plus the ride height."""
    h, _ = world.terrain.height_at(Q)
    out = Q.copy()
    out[:, 2] = h + robot.ride_height
    return out
