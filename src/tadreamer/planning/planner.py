"""The planner's one entry point: ``plan(cloud_or_map, waypoints, robot) -> PlanResult``.

Steps: 1. build (or reuse) the map; 2. prepare waypoints and split the mission into pieces;
3. per rolling/flying piece: guide path (straight legs, searched where they collide), B-spline
optimisation with preconditioned L-BFGS, time re-allocation, hard checks (collision, and
κ <= κ_max on the ground); a piece that fails them is split at a guide corner, where the robot
stops and turns in place, down to straight legs that always pass; take-off and landing are
vertical minimum-jerk moves; 4. yaw and sampling every ``sample_dt``; 5. metrics.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame, wrap_angle
from tadreamer.planning.bspline import UniformBSpline
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.mapping import PlanningMap, build_map
from tadreamer.planning.metrics import trajectory_metrics
from tadreamer.planning.optimizer import PieceProblem, fit_terrain_height, optimize_piece
from tadreamer.planning.profiles import RestToRest, min_jerk_fraction, rest_to_rest
from tadreamer.planning.segments import Piece, PreparedWaypoint, guide_path, layout_pieces, prepare_waypoints
from tadreamer.planning.timing import (
    allocate,
    arc_to_parameter,
    initial_control_points,
    limit_ratio,
)
from tadreamer.planning.yaw import air_yaw, ground_yaw, turn_duration, unwrap_to
from tadreamer.types import Event, Mode, PointCloud, Trajectory, Waypoints

__all__ = ["PlanResult", "PlannedPiece", "plan"]

Motion = UniformBSpline | RestToRest


@dataclass(frozen=True, eq=False)
class PlannedPiece:
    """A timed piece: ``kind`` ground/air/takeoff/land/turn, motion over [t0, t0 + duration] s."""

    kind: str
    mode: Mode
    segment: int
    t0: float
    motion: Motion
    ref_indices: tuple[int, ...] = ()
    ref_times: tuple[float, ...] = ()
    ref_yaws: tuple[float, ...] = ()
    iterations: int = 0
    end_yaw: float = float("nan")

    @property
    def duration(self) -> float:
        return float(self.motion.duration)


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned mission: the sampled ``trajectory`` (``world``), its metrics and per-stage timing."""

    trajectory: Trajectory
    metrics: dict[str, Any]
    timing: dict[str, float]
    robot: RobotConfig
    pieces: tuple[PlannedPiece, ...]
    waypoints: tuple[PreparedWaypoint, ...]
    warnings: tuple[str, ...]

    @property
    def control_points(self) -> tuple[FloatArray, tuple[Mode, ...]]:
        """All B-spline control points (M, 3) of the mission and the mode tag of each."""
        pts, modes = [], []
        for p in self.pieces:
            if isinstance(p.motion, UniformBSpline):
                pts.append(p.motion.control_points)
                modes.extend([p.mode] * len(p.motion.control_points))
        return (np.vstack(pts) if pts else np.zeros((0, 3))), tuple(modes)

    def to_dict(self) -> dict[str, Any]:
        """The trajectory JSON contract: ``{"robot", "samples", "metrics"}``."""
        return {
            "robot": self.robot.to_dict(),
            "samples": [s.to_dict() for s in self.trajectory.samples()],
            "metrics": self.metrics,
        }

    def __repr__(self) -> str:
        m = self.metrics
        return (
            f"PlanResult({len(self.trajectory)} samples, {m['duration_s']:.1f} s, {m['length_m']:.1f} m, "
            f"takeoffs={m['takeoffs']}, min clearance={m['min_clearance_m']:.3f} m)"
        )


def plan(
    cloud: PointCloud | PlanningMap,
    waypoints: Waypoints,
    robot: RobotConfig | None = None,
) -> PlanResult:
    """Plan a collision-free, mode-tagged trajectory through ``waypoints`` on the measured map.

    ``cloud`` is the measured cloud in ``world`` (z up) or a map from :func:`build_map` (reuse it
    for many plans). Waypoints must be in ``world``; their modes decide ground vs air segments.
    Raises :class:`~tadreamer.planning.errors.PlanningInfeasibleError` naming the blocked segment.
    """
    robot = robot or (cloud.robot if isinstance(cloud, PlanningMap) else RobotConfig())
    if waypoints.frame is not Frame.WORLD:
        raise ValidationError(
            f"waypoints must be in the 'world' frame for planning, but they are in '{waypoints.frame.value}'"
        )
    timing: dict[str, float] = {}
    t_start = time.perf_counter()
    with threadpool_limits(1):
        if isinstance(cloud, PlanningMap):
            world = cloud
            outside = ~world.contains_xy(waypoints.positions)
            if outside.any():
                i = int(np.argmax(outside))
                raise ValidationError(
                    f"waypoint {i} at {waypoints[i].position.tolist()} lies outside the map"
                )
        else:
            world = build_map(cloud, robot, include=waypoints.positions)
            timing["map_s"] = time.perf_counter() - t_start
        t0 = time.perf_counter()
        prepared = prepare_waypoints(world, waypoints, robot)
        pieces = layout_pieces(world, prepared, robot)
        timing["prepare_s"] = time.perf_counter() - t0
        stage = {"search_s": 0.0, "optimize_s": 0.0, "check_s": 0.0}
        warnings: list[str] = []
        fits = [_plan_piece(world, p, robot, stage, warnings) for p in pieces]
        timing.update(stage)
        t1 = time.perf_counter()
        planned = _assemble(pieces, fits, prepared, robot)
        traj = _sample(planned, robot, prepared[0].yaw)
        timing["sample_s"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        metrics = trajectory_metrics(traj, world, robot, prepared, planned)
        timing["metrics_s"] = time.perf_counter() - t2
    timing["plan_s"] = time.perf_counter() - t_start - timing.get("map_s", 0.0)
    timing["total_s"] = time.perf_counter() - t_start
    metrics["planning_time_s"] = dict(timing)
    metrics["warnings"] = list(warnings)
    return PlanResult(traj, metrics, timing, robot, tuple(planned), tuple(prepared), tuple(warnings))


# --------------------------------------------------------------------------- one piece


@dataclass(frozen=True, eq=False)
class _Fit:
    """One timed motion of a piece and the references it carries (``refs`` indexes the piece's)."""

    motion: Motion
    params: FloatArray
    iterations: int
    refs: tuple[int, ...] = ()
    how: str = "smooth"


def _plan_piece(
    world: PlanningMap, piece: Piece, robot: RobotConfig, stage: dict[str, float], warnings: list[str]
) -> list[_Fit]:
    """Motions of one piece, in order (more than one where the piece had to stop at a corner)."""
    if piece.kind == "takeoff":
        return [
            _Fit(
                rest_to_rest(piece.start, piece.end, robot.takeoff.speed, robot.air.max_acceleration),
                np.zeros(0),
                0,
            )
        ]
    if piece.kind == "land":
        return [
            _Fit(
                rest_to_rest(piece.start, piece.end, robot.landing.speed, robot.air.max_acceleration),
                np.zeros(0),
                0,
            )
        ]
    t0 = time.perf_counter()
    poly, ref_arc = guide_path(world, piece, robot)
    stage["search_s"] += time.perf_counter() - t0
    length = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))
    if length < 1e-3:
        return [_Fit(RestToRest(piece.start, piece.end, DWELL_S), np.zeros(0), 0)]
    fits = _fit_guide(world, piece, poly, ref_arc, np.arange(len(piece.references)), robot, stage, warnings)
    if len(fits) > 1:
        warnings.append(
            f"segment {piece.segment} ({piece.mode.value}): no smooth curve met every limit; it stops "
            f"and turns in place at {len(fits) - 1} corner(s) of its collision-free guide path"
        )
    return fits


def _fit_guide(
    world: PlanningMap,
    piece: Piece,
    poly: FloatArray,
    ref_arc: FloatArray,
    ref_ids: NDArray[np.int64],
    robot: RobotConfig,
    stage: dict[str, float],
    warnings: list[str],
) -> list[_Fit]:
    """Smooth B-spline along the guide ``poly`` (K, 3) through its references, else split.

    An accepted curve is collision-free (dense check) and, on the ground, has κ <= κ_max
    wherever it moves. When neither optimisation round gives one, the guide is split at the
    interior vertex nearest the violation and each half is fitted on its own, at rest at the
    split (where a ground robot turns in place). A single straight leg is always accepted: its
    control points are collinear (κ = 0) and it stays on the checked guide leg.
    """
    if len(poly) == 2:
        return [_straight(world, piece, poly, ref_arc, ref_ids, robot, stage)]
    result, where = _smooth(world, piece, poly, ref_arc, ref_ids, robot, stage)
    if result is not None:
        return [result]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    k = 1 + int(np.argmin(np.abs(arc[1:-1] - where)))  # the interior vertex nearest the violation
    first = ref_arc < arc[k] - 1e-9
    second = ref_arc > arc[k] + 1e-9
    return _fit_guide(
        world, piece, poly[: k + 1], ref_arc[first], ref_ids[first], robot, stage, warnings
    ) + _fit_guide(world, piece, poly[k:], ref_arc[second] - arc[k], ref_ids[second], robot, stage, warnings)


def _smooth(
    world: PlanningMap,
    piece: Piece,
    poly: FloatArray,
    ref_arc: FloatArray,
    ref_ids: NDArray[np.int64],
    robot: RobotConfig,
    stage: dict[str, float],
) -> tuple[_Fit | None, float]:
    """The optimised curve if one round meets every hard check, else None and the arc length
    (m along the guide) of the worst violation."""
    length = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))
    lim = robot.ground if piece.mode is Mode.GROUND else robot.air
    opts = robot.planner
    w0 = opts.weights
    stop = opts.stopping
    longer = dataclasses.replace(stop, max_iterations=4 * stop.max_iterations)
    # each round is more conservative: (weights, stopping)
    rounds = (
        (w0, stop),
        (dataclasses.replace(w0, clearance=w0.clearance * 10, curvature=w0.curvature * 20), longer),
    )
    refs = piece.references[ref_ids] if len(ref_ids) else np.zeros((0, 3))
    iterations = 0
    where = 0.5 * length
    worst = -np.inf
    frac = opts.nominal_speed_fraction
    for weights, stopping in rounds:
        r = dataclasses.replace(robot, planner=dataclasses.replace(opts, weights=weights))
        t1 = time.perf_counter()
        n, dt, pt, ps = allocate(
            length, frac * lim.max_speed, frac * lim.max_acceleration, opts.knot_interval
        )
        Q = initial_control_points(poly, n, (pt, ps))
        if piece.mode is Mode.GROUND:
            Q = _on_terrain(world, Q, robot)
        params = arc_to_parameter(ref_arc, n, (pt, ps))
        for _ in range(opts.max_reallocations + 1):
            problem = PieceProblem(piece.mode, Q, dt, refs, params, world, r, opts.cost_samples_per_knot)
            res = optimize_piece(problem, stopping)
            iterations += res.iterations
            Q = res.control_points
            ratio = limit_ratio(UniformBSpline(Q, dt), piece.mode, robot)
            if ratio <= 1.0:
                break
            dt *= ratio * 1.02
        spline = _meet_limits(UniformBSpline(Q, dt), piece.mode, robot)
        stage["optimize_s"] += time.perf_counter() - t1
        t2 = time.perf_counter()
        violation = _violation(world, spline, piece.mode, robot)
        stage["check_s"] += time.perf_counter() - t2
        if violation is None:
            return _Fit(spline, params, iterations, tuple(int(i) for i in ref_ids)), 0.0
        t_bad, badness = violation
        if badness > worst:
            worst = badness
            P, _, _ = spline.evaluate(np.array([t_bad]))
            where = float(_arc_of(poly, P[0]))
    return None, where


def _straight(
    world: PlanningMap,
    piece: Piece,
    leg: FloatArray,
    ref_arc: FloatArray,
    ref_ids: NDArray[np.int64],
    robot: RobotConfig,
    stage: dict[str, float],
) -> _Fit:
    """Rest-to-rest motion along one straight guide leg (2, 3): collinear control points at a
    trapezoidal pace (κ = 0, on the checked leg), ground height fitted to the terrain."""
    t1 = time.perf_counter()
    lim = robot.ground if piece.mode is Mode.GROUND else robot.air
    opts = robot.planner
    length = float(np.linalg.norm(leg[1] - leg[0]))
    n, dt, pt, ps = allocate(length, lim.max_speed, lim.max_acceleration, opts.knot_interval)
    Q = initial_control_points(leg, n, (pt, ps))
    if piece.mode is Mode.GROUND:
        Q = fit_terrain_height(_on_terrain(world, Q, robot), dt, world, robot)
    spline = _meet_limits(UniformBSpline(Q, dt), piece.mode, robot)
    stage["optimize_s"] += time.perf_counter() - t1
    return _Fit(spline, arc_to_parameter(ref_arc, n, (pt, ps)), 0, tuple(int(i) for i in ref_ids), "straight")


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
    h, _ = world.terrain.height_at(Q)
    out = Q.copy()
    out[:, 2] = h + robot.ride_height
    return out


def _violation(
    world: PlanningMap, spline: UniformBSpline, mode: Mode, robot: RobotConfig
) -> tuple[float, float] | None:
    """The worst hard-limit violation of a curve as (time s, badness), or None when it is clean.

    Dense samples (16 per knot and at most half a cell apart): a collision (closer than the
    radius to an obstacle; in the air also to the terrain) has badness 1 + depth (m); a ground
    curvature above κ_max where the planar speed is at least ``moving_speed``, κ/κ_max − 1.
    """
    n = len(spline.control_points)
    Q = spline.control_points
    arc = float(np.sum(np.linalg.norm(np.diff(Q, axis=0), axis=1)))
    m = max(16 * (n - 3), math.ceil(arc / (0.5 * world.terrain.grid.resolution)))
    t = np.linspace(0.0, spline.duration, m + 1)
    P, V, A = spline.evaluate(t)
    if mode is Mode.GROUND:
        d, _ = world.band.query(P)
    else:
        d, _ = world.esdf.query(P)
        h, _ = world.terrain.height_at(P)
        d = np.minimum(d, P[:, 2] - h)
    bad = d < robot.radius - 1e-3
    if bad.any():
        i = int(np.argmin(d))
        return float(t[i]), 1.0 + float(robot.radius - d[i])
    if mode is Mode.GROUND:
        kappa = planar_curvature(V, A, robot.planner.moving_speed)
        i = int(np.argmax(kappa))
        if kappa[i] > robot.ground.max_curvature * (1 + 1e-6):
            return float(t[i]), float(kappa[i] / robot.ground.max_curvature - 1.0)
    return None


def planar_curvature(V: FloatArray, A: FloatArray, moving_speed: float) -> FloatArray:
    """|vₓa_y − v_ya_x| / |v|³ (1/m) where the planar speed >= ``moving_speed``, else 0."""
    s = np.hypot(V[:, 0], V[:, 1])
    moving = s >= moving_speed
    out = np.zeros(len(V))
    out[moving] = np.abs(V[moving, 0] * A[moving, 1] - V[moving, 1] * A[moving, 0]) / s[moving] ** 3
    return out


# --------------------------------------------------------------------------- timeline and yaw


def _assemble(
    pieces: list[Piece], fits: list[list[_Fit]], prepared: list[PreparedWaypoint], robot: RobotConfig
) -> list[PlannedPiece]:
    """Timed pieces in order (a piece fitted in parts gives one planned piece per part)."""
    out: list[PlannedPiece] = []
    t = 0.0
    for piece, parts in zip(pieces, fits, strict=True):
        for k, fit in enumerate(parts):
            motion = fit.motion
            ref_times: tuple[float, ...] = ()
            if isinstance(motion, UniformBSpline) and len(fit.params):
                ref_times = tuple(
                    float(v) for v in np.clip(fit.params, 0, len(motion.control_points) - 3) * motion.interval
                )
            out.append(
                PlannedPiece(
                    piece.kind,
                    piece.mode,
                    piece.segment,
                    t,
                    motion,
                    tuple(piece.ref_indices[i] for i in fit.refs),
                    ref_times,
                    tuple(float(piece.ref_yaws[i]) for i in fit.refs),
                    fit.iterations,
                    piece.end_yaw if k == len(parts) - 1 else float("nan"),
                )
            )
            t += motion.duration
    return out


def _ground_initial_heading(piece: PlannedPiece, robot: RobotConfig) -> float | None:
    if piece.duration <= 0:
        return None
    _, V, _ = piece.motion.evaluate(np.linspace(0.0, piece.duration, 200))
    yaw, moving = ground_yaw(V, robot.planner.moving_speed)
    return float(yaw[0]) if moving else None


#: Seconds a robot dwells where a rolling piece has no length (e.g. landing then taking off again).
DWELL_S = 0.5


def _local_grid(s0: float, duration: float, dt: float) -> FloatArray:
    """Local times of a piece starting at global s0: 0, then the global multiples of dt inside it."""
    k0 = math.floor(s0 / dt + 1e-9) + 1
    grid = np.arange(k0, math.floor((s0 + duration) / dt - 1e-9) + 1) * dt - s0
    return np.concatenate([[0.0], grid[grid > 1e-9]])


def _evaluate(group: list[PlannedPiece], starts: list[float], dt: float):
    times, pos, vel, acc = [], [], [], []
    for q, s0 in zip(group, starts, strict=True):
        tl = _local_grid(s0, q.duration, dt)
        P, V, A = q.motion.evaluate(tl)
        times.append(tl)
        pos.append(P)
        vel.append(V)
        acc.append(A)
    return times, pos, vel, acc


def _sample(planned: list[PlannedPiece], robot: RobotConfig, initial_yaw: float | None) -> Trajectory:
    """Sample every ``sample_dt`` (plus every piece start and the end), with yaw, modes and events."""
    dt = robot.planner.sample_dt
    heading0 = [(_ground_initial_heading(p, robot) if p.kind == "ground" else None) for p in planned]
    prev_yaw = initial_yaw
    chunks: list[tuple] = []
    pending_land = False

    def emit(t, P, V, A, Y, modes, events) -> None:
        nonlocal pending_land
        if pending_land:
            events[0] = Event.LAND
            pending_land = False
        chunks.append((t, P, V, A, Y, modes, events))

    shift = 0.0
    i = 0
    while i < len(planned):
        p = planned[i]
        group = [p]
        if p.kind == "air" and i + 1 < len(planned) and planned[i + 1].kind == "land":
            group.append(planned[i + 1])
        n_group = len(group)
        starts = list(np.cumsum([p.t0 + shift] + [q.duration for q in group[:-1]]))
        times, pos, vel, acc = _evaluate(group, starts, dt)
        if p.kind == "ground":
            h0 = heading0[i]
            if prev_yaw is None:
                prev_yaw = 0.0 if h0 is None else h0
            if h0 is None:
                yaws = [np.full(len(times[0]), prev_yaw)]
            else:
                h0u = float(unwrap_to(prev_yaw, np.array([h0]))[0])
                T_turn = turn_duration(h0u - prev_yaw, robot.ground.max_yaw_rate)
                if T_turn > 0:
                    emit(*_turn_chunk(pos[0][0], prev_yaw, h0u, T_turn, starts[0], dt))
                    shift += T_turn
                    starts = [s + T_turn for s in starts]
                    times, pos, vel, acc = _evaluate(group, starts, dt)
                yaws = [ground_yaw(vel[0], robot.planner.moving_speed, initial=h0u)[0]]
        elif p.kind == "takeoff":
            if prev_yaw is None:
                prev_yaw = 0.0
            yaws = [np.full(len(times[0]), prev_yaw)]
        else:  # flight, with its landing when one follows
            if prev_yaw is None:
                refs = [y for y in p.ref_yaws if np.isfinite(y)]
                d = pos[0][-1] - pos[0][0]
                prev_yaw = (
                    refs[0] if refs else (math.atan2(d[1], d[0]) if np.hypot(d[0], d[1]) > 1e-6 else 0.0)
                )
            span = sum(q.duration for q in group)
            target = np.nan
            j = i + len(group)
            if len(group) == 2 and j < len(planned) and heading0[j] is not None:
                target = heading0[j]  # touchdown facing the way it will roll
            elif np.isfinite(group[-1].end_yaw):
                target = group[-1].end_yaw
            elif p.ref_yaws and np.isfinite(p.ref_yaws[-1]):
                target = p.ref_yaws[-1]
            at = np.concatenate([[0.0], np.asarray(p.ref_times), [span]])
            ay = np.concatenate([[prev_yaw], np.asarray(p.ref_yaws), [target]])
            t_all = np.concatenate([tl + (s - starts[0]) for tl, s in zip(times, starts, strict=True)])
            y_all = air_yaw(t_all, at, ay, robot.air.max_yaw_rate)
            yaws = np.split(y_all, np.cumsum([len(tl) for tl in times])[:-1])
            rest = float(wrap_angle(target - y_all[-1])) if np.isfinite(target) else 0.0
            if abs(rest) > math.radians(0.5):
                # the flight was too short to turn at the rate limit: finish the turn hovering
                # where the flight stops (above the landing cell), then descend facing the heading
                y_end = float(yaws[0][-1])
                T_turn = turn_duration(float(wrap_angle(target - y_end)), robot.air.max_yaw_rate)
                tl, s0 = times[0], starts[0]
                emit(tl + s0, pos[0], vel[0], acc[0], yaws[0], [Mode.AIR] * len(tl), [None] * len(tl))
                y_goal = y_end + float(wrap_angle(target - y_end))
                emit(*_turn_chunk(pos[0][-1], y_end, y_goal, T_turn, s0 + p.duration, dt, Mode.AIR))
                shift += T_turn
                group, times, pos, vel, acc = group[1:], times[1:], pos[1:], vel[1:], acc[1:]
                starts = [s + T_turn for s in starts[1:]]
                if group:
                    times, pos, vel, acc = _evaluate(group, starts, dt)
                yaws = [np.full(len(tl), y_goal) for tl in times]
                prev_yaw = y_goal
        for q, tl, s0, P, V, A, Y in zip(group, times, starts, pos, vel, acc, yaws, strict=True):
            events: list[Event | None] = [None] * len(tl)
            if q.kind == "takeoff":
                events[0] = Event.TAKEOFF
            emit(tl + s0, P, V, A, Y, [q.mode] * len(tl), events)
        pending_land = bool(group) and group[-1].kind == "land"
        if yaws:
            prev_yaw = float(yaws[-1][-1])
        i += n_group
        if p.kind == "ground" and np.isfinite(p.end_yaw) and prev_yaw is not None:  # face the end yaw
            goal = prev_yaw + float(wrap_angle(p.end_yaw - prev_yaw))
            T_turn = turn_duration(goal - prev_yaw, robot.ground.max_yaw_rate)
            if T_turn > 0:
                t_end = p.t0 + shift + p.duration
                P_end, _, _ = p.motion.evaluate(np.array([p.duration]))
                emit(*_turn_chunk(P_end[0], prev_yaw, goal, T_turn, t_end, dt))
                shift += T_turn
                prev_yaw = goal
    last = planned[-1]
    end_t = float(sum(q.duration for q in planned)) + shift
    if end_t > chunks[-1][0][-1] + 1e-9:
        P, _, _ = last.motion.evaluate(np.array([last.duration]))
        emit(
            np.array([end_t]),
            P,
            np.zeros((1, 3)),
            np.zeros((1, 3)),
            np.array([prev_yaw]),
            [last.mode],
            [None],
        )
    t = np.concatenate([c[0] for c in chunks])
    cols = [np.concatenate([c[k] for c in chunks]) for k in range(1, 5)]
    modes = [m for c in chunks for m in c[5]]
    events = [e for c in chunks for e in c[6]]
    modes = [Mode.GROUND if e is Event.LAND else m for m, e in zip(modes, events, strict=True)]
    return Trajectory(t, cols[0], cols[1], cols[2], cols[3], tuple(modes), tuple(events), Frame.WORLD)


def _turn_chunk(
    position: FloatArray,
    yaw0: float,
    yaw1: float,
    duration: float,
    t0: float,
    dt: float,
    mode: Mode = Mode.GROUND,
):
    """Samples of an in-place (or hovering) minimum-jerk turn yaw0 → yaw1 starting at global time t0."""
    tl = _local_grid(t0, duration, dt)
    s, _, _ = min_jerk_fraction(tl / duration)
    n = len(tl)
    P = np.repeat(np.asarray(position, dtype=np.float64)[None], n, 0)
    return (
        tl + t0,
        P,
        np.zeros((n, 3)),
        np.zeros((n, 3)),
        yaw0 + s * (yaw1 - yaw0),
        [mode] * n,
        [None] * n,
    )
