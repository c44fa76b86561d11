"""The planner's one entry point: ``plan(cloud_or_map, waypoints, robot) -> PlanResult``.

Steps: 1. build (or reuse) the map; 2. prepare waypoints (the stop of an object goal on the
approach side, :mod:`.stop`; every move beyond the clearance a warning), repair their modes
where asked (:mod:`.repair`) and split the mission into pieces (:mod:`.segments`); 3. fit every piece
(:mod:`.fitting`: guide path, optimised B-spline, hard checks, split at corners where needed;
vertical take-offs and landings); 4. lay the motions on one timeline (:mod:`.timeline`) and
sample it with yaw and turns (:mod:`.sampling`); 5. metrics (:mod:`.metrics`) and what the path
rests on (unobserved space, imagined geometry). Inside, everything is in the map's local frame
(``world − map.offset``); the result is in ``world``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import threadpool_limits

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame
from tadreamer.io.trajectory import TrajectoryDocument
from tadreamer.planning.bspline import UniformBSpline
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.fitting import Motion, fit_piece
from tadreamer.planning.mapping import PlanningMap, build_map
from tadreamer.planning.metrics import LegProvenance, TrajectoryMetrics, leg_provenance, trajectory_metrics
from tadreamer.planning.profiles import RestToRest
from tadreamer.planning.repair import MODE_POLICIES, ModeRepair, repair_modes
from tadreamer.planning.sampling import sample_trajectory
from tadreamer.planning.segments import PreparedWaypoint, layout_pieces, prepare_waypoints
from tadreamer.planning.stop import move_warnings
from tadreamer.planning.timeline import PlannedPiece, assemble
from tadreamer.types import Mode, PointCloud, Trajectory, Waypoints

__all__ = ["PlanResult", "PlannedPiece", "plan"]


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned mission: the sampled ``trajectory`` (``world``), its ``metrics``, the seconds
    per stage (``timing``: map_s when the map was built here, prepare_s, search_s, optimize_s,
    check_s, sample_s, metrics_s, plan_s without the map, total_s), the ``robot`` used, the
    timed ``pieces``, the prepared ``waypoints`` and the ``warnings`` (all in ``world``). With
    ``modes="repair"``, ``repairs`` lists every change to the mode labels; ``imagined`` (N,)
    marks the samples resting on imagined geometry when the map has some (else None); ``legs``
    says per mode segment how much runs through unobserved space or over imagined terrain;
    ``unobserved`` (N,) marks the samples in unobserved space (a flying sample in a voxel no
    sensor ray crossed, a rolling one over ground not measured near it: the samples the metric
    ``unobserved_length_m`` counts the interval after), or None where not computed."""

    trajectory: Trajectory
    metrics: TrajectoryMetrics
    timing: dict[str, float]
    robot: RobotConfig
    pieces: tuple[PlannedPiece, ...]
    waypoints: tuple[PreparedWaypoint, ...]
    warnings: tuple[str, ...]
    modes: str = "strict"
    repairs: tuple[ModeRepair, ...] = ()
    imagined: NDArray[np.bool_] | None = None
    legs: tuple[LegProvenance, ...] = ()
    unobserved: NDArray[np.bool_] | None = None

    @property
    def control_points(self) -> tuple[FloatArray, tuple[Mode, ...]]:
        """All B-spline control points (M, 3) of the mission and the mode tag of each."""
        pts, modes = [], []
        for p in self.pieces:
            if isinstance(p.motion, UniformBSpline):
                pts.append(p.motion.control_points)
                modes.extend([p.mode] * len(p.motion.control_points))
        return (np.vstack(pts) if pts else np.zeros((0, 3))), tuple(modes)

    def to_document(self) -> TrajectoryDocument:
        """The trajectory file's content: every robot parameter, the samples, and the metrics
        with the planning times (``planning_time_s``) and ``warnings``; per sample ``imagined``
        when the map had imagined geometry and ``unobserved``; ``repairs`` (and the mode policy)
        when repairing; ``stop`` (how it was placed, from, to, moved_m; ``world``) when the goal is
        an object."""
        metrics = {
            **self.metrics.to_dict(),
            "planning_time_s": dict(self.timing),
            "warnings": list(self.warnings),
        }
        fields = {} if self.imagined is None else {"imagined": [bool(v) for v in self.imagined]}
        if self.unobserved is not None:
            fields["unobserved"] = [bool(v) for v in self.unobserved]
        extra: dict[str, Any] = {}
        if self.modes == "repair":
            extra = {"modes": self.modes, "repairs": [r.to_dict() for r in self.repairs]}
        stop = self.waypoints[-1] if self.waypoints else None
        if stop is not None and stop.placed:  # an object goal (planning.stop)
            extra["stop"] = {
                "object_goal": True,
                "placed": stop.placed,
                "waypoint": stop.index,
                "from": [float(v) for v in stop.original],
                "to": [float(v) for v in stop.position],
                "moved_m": stop.moved,
            }
        return TrajectoryDocument(self.trajectory, self.robot.to_dict(), metrics, fields, extra)

    def to_dict(self) -> dict[str, Any]:
        """The trajectory JSON contract: ``{"robot", "samples", "metrics"}`` (+ the extras)."""
        return self.to_document().to_dict()

    def __repr__(self) -> str:
        m = self.metrics
        return (
            f"PlanResult({len(self.trajectory)} samples, {m.duration_s:.1f} s, {m.length_m:.1f} m, "
            f"takeoffs={m.takeoffs}, min clearance={m.min_clearance_m:.3f} m)"
        )


def plan(
    cloud: PointCloud | PlanningMap,
    waypoints: Waypoints,
    robot: RobotConfig | None = None,
    *,
    viewpoints: ArrayLike | None = None,
    imagined: PointCloud | None = None,
    modes: str = "strict",
    prefer_ground: bool = False,
    warm_start: Trajectory | None = None,
) -> PlanResult:
    """Plan a collision-free, mode-tagged trajectory through ``waypoints`` on the measured map.

    ``cloud`` is the measured cloud in ``world`` (z up) or a map from :func:`build_map` (reuse it
    for many plans; ``viewpoints`` and ``imagined`` then belong to ``build_map``). Waypoints
    must be in ``world``; the first is where the robot is (its footprint is ground when it is a
    ground waypoint). ``viewpoints`` (K, 3) are the sensor origins in ``world`` (see
    :func:`build_map`); ``imagined`` the calibrated imagined cloud in ``world``, used where the
    measured cloud has no ground. ``modes``: ``"strict"`` obeys the waypoints' mode labels (or
    fails naming the blocked segment), ``"repair"`` flies around blocked ground legs and, with
    ``prefer_ground`` ("fly only if you must"), rolls flights whose ground path is free and
    cheaper (see :mod:`tadreamer.planning.repair`). ``warm_start``: the trajectory being
    replanned (``world``); each piece's guide follows it where it still fits the new map and
    mission (:mod:`tadreamer.planning.warm`), so a replan starts from a smooth curve. Raises
    :class:`~tadreamer.planning.errors.PlanningInfeasibleError` naming the blocked segment.
    """
    robot = robot or (cloud.robot if isinstance(cloud, PlanningMap) else RobotConfig())
    if waypoints.frame is not Frame.WORLD:
        raise ValidationError(
            f"waypoints must be in the 'world' frame for planning, but they are in '{waypoints.frame.value}'"
        )
    if modes not in MODE_POLICIES:
        raise ValidationError(f"modes must be one of {', '.join(MODE_POLICIES)}, but got {modes!r}")
    timing: dict[str, float] = {}
    t_start = time.perf_counter()
    with threadpool_limits(1):
        # 1. the map
        if isinstance(cloud, PlanningMap):
            if viewpoints is not None or imagined is not None:
                raise ValidationError("viewpoints and imagined are map inputs: pass them to build_map")
            world = cloud
            local = world.to_local(waypoints.positions)
            outside = ~world.contains_xy(local)
            if outside.any():
                i = int(np.argmax(outside))
                raise ValidationError(
                    f"waypoint {i} at {waypoints[i].position.tolist()} lies outside the map"
                )
        else:
            start = waypoints[0].position if waypoints[0].mode is Mode.GROUND else None
            world = build_map(
                cloud,
                robot,
                include=waypoints.positions,
                viewpoints=viewpoints,
                start=start,
                imagined=imagined,
            )
            timing["map_s"] = time.perf_counter() - t_start
            local = world.to_local(waypoints.positions)
        wps = waypoints.with_positions(local)
        # 2. waypoints, mode repair and pieces
        t0 = time.perf_counter()
        prepared = prepare_waypoints(world, wps, robot)
        repairs: list[ModeRepair] = []
        if modes == "repair":
            prepared, repairs = repair_modes(world, prepared, robot, prefer_ground)
        pieces = layout_pieces(world, prepared, robot)
        timing["prepare_s"] = time.perf_counter() - t0
        # 3. every piece's motions
        stage = {"search_s": 0.0, "optimize_s": 0.0, "check_s": 0.0}
        warnings: list[str] = [f"mode repair: {r.reason}" for r in repairs]
        warnings.extend(move_warnings(world, prepared, robot))
        warm = _warm_paths(world, warm_start)
        fits = [fit_piece(world, p, robot, stage, warnings, warm.get(p.mode)) for p in pieces]
        timing.update(stage)
        # 4. timeline and samples
        t1 = time.perf_counter()
        planned = assemble(pieces, fits)
        traj = sample_trajectory(planned, robot, prepared[0].yaw)
        timing["sample_s"] = time.perf_counter() - t1
        # 5. metrics, and what the path rests on
        t2 = time.perf_counter()
        metrics = trajectory_metrics(traj, world, robot, prepared, planned)
        legs = leg_provenance(world, planned)
        warnings.extend(_provenance_warnings(world, legs, robot))
        warnings.extend(_uncertainty_warnings(waypoints, robot))
        marks = world.imagined_cells(traj.position) if world.has_imagined else None
        rolling = np.array([m is Mode.GROUND for m in traj.modes], dtype=bool)
        unseen = world.unobserved(traj.position, rolling)
        timing["metrics_s"] = time.perf_counter() - t2
    timing["plan_s"] = time.perf_counter() - t_start - timing.get("map_s", 0.0)
    timing["total_s"] = time.perf_counter() - t_start
    return PlanResult(
        _shift_trajectory(traj, world.offset),
        metrics,
        timing,
        robot,
        tuple(_shift_piece(p, world.offset) for p in planned),
        tuple(_shift_waypoint(w, world.offset) for w in prepared),
        tuple(warnings),
        modes,
        tuple(repairs),
        marks,
        tuple(legs),
        unseen,
    )


def _warm_paths(world: PlanningMap, traj: Trajectory | None) -> dict[Mode, FloatArray]:
    """Per mode, the warm-start trajectory's samples of that mode in the map's frame."""
    if traj is None or len(traj) == 0:
        return {}
    if traj.frame is not Frame.WORLD:
        raise ValidationError(f"warm_start must be in the 'world' frame, but it is in '{traj.frame.value}'")
    local = world.to_local(traj.position)
    modes = np.array([m.value for m in traj.modes])
    return {m: local[modes == m.value] for m in (Mode.GROUND, Mode.AIR) if np.any(modes == m.value)}


def _uncertainty_warnings(waypoints: Waypoints, robot: RobotConfig) -> list[str]:
    """One warning naming the waypoints whose stated bound (``uncertainty_m``, 95 %, from the
    calibration) exceeds the clearance the planner keeps (radius + safety margin): the path
    near them is only as good as the calibration. Waypoints without a bound say nothing."""
    clearance = robot.radius + robot.planner.safety_margin
    bounds = waypoints.uncertainties
    over = np.flatnonzero(np.nan_to_num(bounds, nan=0.0) > clearance)
    if not len(over):
        return []
    worst = int(over[np.argmax(bounds[over])])
    names = ", ".join(str(int(i)) for i in over)
    return [
        f"waypoints {names}: the calibration states them only to within {bounds[worst]:.2f} m (95 %, "
        f"waypoint {worst}), more than the {clearance:.2f} m clearance the planner keeps; re-measure or "
        "widen the clearance where the path passes near obstacles"
    ]


def _provenance_warnings(world: PlanningMap, legs: list[LegProvenance], robot: RobotConfig) -> list[str]:
    """One warning per mode segment that depends on unobserved space or imagined geometry."""
    out = []
    for leg in legs:
        span = f"waypoint {leg.first}" if leg.first == leg.last else f"waypoints {leg.first}→{leg.last}"
        head = f"segment {leg.segment} ({leg.mode.value}, {span})"
        if leg.unobserved_m > max(0.05, 0.01 * leg.length_m):
            if leg.mode is Mode.GROUND:
                what = "over ground the sensor did not measure near the path"
            else:
                what = f"through space no sensor ray observed (planner.unknown = '{robot.planner.unknown}')"
                if world.seen_free is None:
                    what += "; no sensor viewpoints were given, so no space is known to be free"
            out.append(f"{head}: {leg.unobserved_m:.1f} of its {leg.length_m:.1f} m run {what}")
        if leg.imagined_m > 0.05:
            out.append(
                f"{head}: {leg.imagined_m:.1f} of its {leg.length_m:.1f} m rest on imagined geometry only; "
                "replan as measured data arrives"
            )
    return out


def _shift_trajectory(traj: Trajectory, offset: FloatArray) -> Trajectory:
    if not np.any(offset):
        return traj
    return dataclasses.replace(traj, position=traj.position + offset)


def _shift_motion(motion: Motion, offset: FloatArray) -> Motion:
    if isinstance(motion, UniformBSpline):
        return UniformBSpline(motion.control_points + offset, motion.interval)
    return RestToRest(motion.start + offset, motion.end + offset, motion.duration)


def _shift_piece(piece: PlannedPiece, offset: FloatArray) -> PlannedPiece:
    if not np.any(offset):
        return piece
    return dataclasses.replace(piece, motion=_shift_motion(piece.motion, offset))


def _shift_waypoint(w: PreparedWaypoint, offset: FloatArray) -> PreparedWaypoint:
    if not np.any(offset):
        return w
    return dataclasses.replace(w, original=w.original + offset, position=w.position + offset)
