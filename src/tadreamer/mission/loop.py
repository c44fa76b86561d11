"""The closed loop: execute part of the plan, observe, grow the map, re-calibrate, replan.

Steps of :func:`run_mission`:

0. Observe at the start; imagine the route from that frame and the instruction (the
   :class:`~tadreamer.mission.world.Imaginer`); fuse the imagined cloud and take its waypoints
   (``start``); put the first ToF frame in the measured map.
1. Per iteration: re-calibrate the imagined cloud against the map (cold the first time, then warm
   from the last result), move the route's waypoints into ``world`` with it, keep those still
   ahead of the robot, plan from the commanded state on the map (the calibrated imagination fills
   in where nothing was measured) and join the plan to the executing trajectory
   (it brakes to rest on the path it is executing, :func:`~tadreamer.mission.replan.brake`, and
   the plan starts from there). When nothing can be planned, the robot first turns in place
   toward the route ahead (:mod:`tadreamer.mission.look`, once per waypoint reached) and plans
   again on what it then sees.
2. Execute to the next decision point (a horizon in distance or time, off any mode change),
   observing every ``check_s``: each new frame grows the map, and a return inside the robot's body
   on the plan ahead ends the step at once.
3. :func:`decide` says what next: the goal reached in the expected mode, a stop condition
   (collision, iterations, robot time, wall time, no plan, a stop asked for from outside, an
   execution the world ended, such as a recording's end) or another iteration. A robot found
   off its command (:data:`OFF_COMMAND_M`) is planned for from where it is.

When the route ahead cannot be planned (and no command is left to follow), the calibration is
voided or ``stall_iterations`` plans in a row bring the robot no closer along the route
(:mod:`tadreamer.mission.progress`), the closed loop re-imagines instead of step 2
(:mod:`tadreamer.mission.reimagine`, within ``max_reimaginations``): the robot comes to rest, a
new imagine round runs from its observation, and the next iteration calibrates the new route cold.
A spent budget is said in the decision.

The open loop is step 0, one plan on the first frame and its execution to the end: the paper's
one-shot pipeline, for comparison. Each iteration is a frozen :class:`Iteration` record; files are
written by :mod:`tadreamer.mission.files` when ``out`` is given.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from tadreamer.calibration import Calibration, CalibrationOptions
from tadreamer.errors import TadreamerError, ValidationError
from tadreamer.frames import FloatArray, Frame, invert_transform, transform_points
from tadreamer.mission.approach import REFINE_REASON, Fallback, Refinement
from tadreamer.mission.config import MissionConfig
from tadreamer.mission.floor import plan_with_seen_floor
from tadreamer.mission.hidden import not_hidden
from tadreamer.mission.look import look_target, look_toward
from tadreamer.mission.maps import MapBuilds
from tadreamer.mission.measured_map import MapUpdate, MeasuredMap
from tadreamer.mission.progress import RouteProgress, along
from tadreamer.mission.recalibrate import Recalibration, recalibrate
from tadreamer.mission.reimagine import Reimagination, ReimaginationSpend, reimagine_here, why_reimagine
from tadreamer.mission.replan import (
    brake,
    contradictions,
    decision_time,
    ground_on_map,
    join,
    near_xy,
    remaining_waypoints,
    state_at,
    tail,
)
from tadreamer.mission.stop import refine_stop
from tadreamer.mission.world import Imagination, Imaginer, World
from tadreamer.planning import RobotConfig, plan
from tadreamer.planning.planner import PlanResult
from tadreamer.reconstruct import fuse_reconstruction, reconstruction_waypoints
from tadreamer.robot_state import Execution, Sensing
from tadreamer.types import Mode, PointCloud, Trajectory, Waypoints

__all__ = ["Decision", "Iteration", "MissionResult", "decide", "run_mission"]

#: A return this much above the ground a rolling robot stands on counts as an obstacle.
STEP_M = 0.1
#: The share of the acceleration limit the robot brakes with at a decision point.
BRAKE_FRACTION = 0.8
#: Imagined points this near (m, x-y) measured ones and above them all by more than PHANTOM_M are
#: dropped: where the map has returns, a misaligned imagined surface above them is an obstacle
#: that is not there (on the slope it closed the path with 30 % of the blocked cells).
IMAGINED_GAP_M = 0.3
PHANTOM_M = 0.05
#: … except within this distance (m, x-y) of the robot: a forward-looking ToF does not see the
#: floor just in front of it, and the imagined floor there is what joins the robot to the map.
BLIND_ZONE_M = 1.0
#: Two commands run to their ends this close (m) to each other: replanning gets no closer.
STALL_M = 0.05
#: A kept command needs at least this much (s) left to execute.
MIN_AHEAD_S = 0.1
#: A decision point this close (s) before a take-off or landing moves past it.
SETTLE_S = 1.0
#: A robot this far (m, x-y) from where its command puts it is not following it (a replayed
#: recording goes its own way; a tracking controller stays within centimetres, the simulator's
#: within 8 cm): the loop plans from where the robot is instead of braking on the command.
OFF_COMMAND_M = 0.5


@dataclass(frozen=True)
class Decision:
    """What the loop does next and why: ``action`` is "reached", "stop" or "continue"."""

    action: str
    reason: str


def decide(
    *,
    finished: bool,
    goal_offset: FloatArray,
    mode_ok: bool,
    tolerance: float,
    collision: bool,
    iterations: int,
    robot_s: float,
    wall_s: float,
    config: MissionConfig,
    no_plan: str | None = None,
    stalled: bool = False,
    requested: str | None = None,
    halted: str | None = None,
    no_progress: str | None = None,
) -> Decision:
    """The loop's next step from its state (a pure function, so every branch is testable):
    a collision stops; the end of the command within ``tolerance`` of the goal (horizontally and
    vertically) in the expected mode is the goal reached; a stop asked for from outside
    (``requested``, e.g. a cancel) or an execution the world ended for its own reason (``halted``,
    e.g. the end of a recording) stops with that reason; the end of a command where the last one
    ended too (``stalled``: replanning gets no closer) stops; no plan, plans that make no progress
    along the route with no re-imagination left (``no_progress``, its reason), or the iteration,
    robot-time or wall-time limit stops; else another iteration."""
    if collision:
        return Decision("stop", "collision")
    off_xy, off_z = float(np.hypot(goal_offset[0], goal_offset[1])), abs(float(goal_offset[2]))
    if finished and off_xy <= tolerance and off_z <= tolerance:
        if mode_ok:
            return Decision("reached", f"at the goal ({off_xy:.2f} m, Δz {off_z:.2f} m)")
        if config.loop == "open":
            return Decision("stop", "the plan ended at the goal in the wrong mode")
    if requested is not None:
        return Decision("stop", requested)
    if halted is not None:
        return Decision("stop", halted)
    if no_plan is not None:
        return Decision("stop", f"no plan: {no_plan}")
    if no_progress is not None:
        return Decision("stop", no_progress)
    if finished and stalled:
        return Decision(
            "stop", f"the plans end {off_xy:.2f} m (Δz {off_z:.2f} m) from the goal and get no closer"
        )
    if config.loop == "open" and finished:
        return Decision("stop", f"the plan ended {off_xy:.2f} m (Δz {off_z:.2f} m) from the goal")
    if iterations >= config.max_iterations:
        return Decision("stop", f"max_iterations ({config.max_iterations}) reached")
    if robot_s >= config.max_robot_s:
        return Decision("stop", f"max_robot_s ({config.max_robot_s:g} s) reached")
    if wall_s >= config.max_wall_s:
        return Decision("stop", f"max_wall_s ({config.max_wall_s:g} s) reached")
    return Decision("continue", "goal not reached yet" if not finished else "the goal moved; replan")


@dataclass(frozen=True, eq=False)
class Iteration:
    """One iteration: the robot clock ``t`` and commanded position where it began, the map update
    (``map_update``, map size), the re-calibration, the remaining route (``world``), the plan
    (None when planning failed, with ``plan_error``), the command executed from here (``command``,
    time from 0 at this iteration: after a replan, braking to rest on the last command for
    ``brake_s``, then the plan; the rest of the last command when it was kept), how far it
    was executed (``until``) and why it stopped there (``stopped_by``), and wall seconds per step
    (``seconds``); ``reimagination`` the round this iteration made instead of executing (None:
    none), ``reimaginations`` the spend so far."""

    index: int
    t: float
    position: FloatArray
    mode: Mode
    map_update: MapUpdate
    recalibration: Recalibration | None
    route: Waypoints | None
    plan: PlanResult | None
    plan_error: str | None
    command: Trajectory | None
    brake_s: float
    until: float
    stopped_by: str
    seconds: dict[str, float]
    warnings: tuple[str, ...] = ()
    reimagination: Reimagination | None = None
    reimaginations: ReimaginationSpend | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "t": self.t,
            "position": [float(v) for v in self.position],
            "mode": self.mode.value,
            "map": self.map_update.to_dict(),
            "recalibration": None
            if self.recalibration is None
            else {"how": self.recalibration.how, "seconds": self.recalibration.seconds},
            "plan_error": self.plan_error,
            "brake_s": self.brake_s,
            "until": self.until,
            "stopped_by": self.stopped_by,
            "seconds": dict(self.seconds),
            "warnings": list(self.warnings),
            "reimagination": None if self.reimagination is None else self.reimagination.to_dict(),
            "reimaginations": None if self.reimaginations is None else self.reimaginations.to_dict(),
        }


@dataclass(frozen=True, eq=False)
class MissionResult:
    """A whole mission: its iterations, the executed states (estimates, ``world``), the final
    decision, the counts the benchmark reports and the map it ended with. ``imagination`` and
    ``T_world_start`` are the route's last imagination and its frame (the first one unless the
    loop re-imagined: ``reimagination`` has every round)."""

    config: MissionConfig
    iterations: tuple[Iteration, ...]
    executed: tuple[Execution, ...]
    decision: Decision
    goal: FloatArray
    goal_mode: Mode
    T_world_start: FloatArray
    imagination: Imagination
    measured: MeasuredMap
    seconds: float
    reimaginations: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)
    reimagination: ReimaginationSpend | None = None

    @property
    def reached(self) -> bool:
        return self.decision.action == "reached"

    @property
    def videos(self) -> int:
        """Videos generated in the mission: its first imagination's and every re-imagination's."""
        spend = self.reimagination
        return self.imagination.videos if spend is None else spend.initial_videos + spend.videos

    @property
    def recalibrations(self) -> int:
        return sum(1 for it in self.iterations if it.recalibration is not None)

    def iteration_seconds(self) -> list[float]:
        """Wall seconds of each iteration's map update + re-calibration + replan."""
        return [it.seconds.get("iteration_s", 0.0) for it in self.iterations]

    def executed_samples(self) -> tuple[FloatArray, FloatArray, tuple[Mode, ...]]:
        """All executed states in order: times (N,), positions (N, 3), modes."""
        ts = [e.t for e in self.executed if len(e.t)]
        if not ts:
            return np.zeros(0), np.zeros((0, 3)), ()
        ps = [e.position for e in self.executed if len(e.t)]
        ms: list[Mode] = [m for e in self.executed for m in e.modes]
        t, p = np.concatenate(ts), np.vstack(ps)
        keep = np.concatenate([[True], np.diff(t) > 1e-9])
        return t[keep], p[keep], tuple(m for m, k in zip(ms, keep, strict=True) if k)

    def summary(self) -> dict[str, Any]:
        secs = self.iteration_seconds()
        t, p, _ = self.executed_samples()
        return {
            "loop": self.config.loop,
            "status": self.decision.action,
            "reason": self.decision.reason,
            "reached": self.reached,
            "iterations": len(self.iterations),
            "recalibrations": self.recalibrations,
            "reimaginations": self.reimaginations,
            "videos": self.videos,
            "reimagination": None if self.reimagination is None else self.reimagination.to_dict(),
            "imagination_source": self.imagination.source,
            "goal": {
                "frame": "world",
                "position": [float(v) for v in self.goal],
                "mode": self.goal_mode.value,
            },
            "final_position": [float(v) for v in p[-1]] if len(p) else None,
            "robot_s": float(t[-1]) if len(t) else 0.0,
            "map_points": len(self.measured),
            "seconds": self.seconds,
            "iteration_s": secs,
            "median_iteration_s": float(np.median(secs)) if secs else None,
            "max_iteration_s": float(max(secs)) if secs else None,
            "notes": list(self.notes),
            "config": self.config.to_dict(),
        }


def run_mission(
    world: World,
    imaginer: Imaginer,
    instruction: str,
    robot: RobotConfig,
    config: MissionConfig | None = None,
    *,
    calibration: CalibrationOptions | None = None,
    on_iteration: Callable[[Iteration], None] | None = None,
    stop: Callable[[], str | None] | None = None,
) -> MissionResult:
    """Run one mission in ``world`` (see the module docstring); ``on_iteration`` gets each record
    as it is made (files, progress). ``stop()`` is asked at each decision point (before a command
    is executed, and when deciding after it): a reason ends the mission there (a cancel).
    Planning failures and stop conditions end it with a reason; bad arguments raise
    ValidationError."""
    cfg = config or MissionConfig()
    started = time.perf_counter()
    # 0. the first observation, the imagined route, the first map
    first = world.observe()
    T_world_start = first.T_world_body
    T_start_world = invert_transform(T_world_start)
    imagination = imaginer.imagine(first, instruction)
    recon = imagination.reconstruction
    fused = fuse_reconstruction(recon, stride=2)
    if len(fused) == 0:
        raise ValidationError("the imagined reconstruction has no valid depth")
    route_start = reconstruction_waypoints(recon, imagination.timeline)
    image_hfov = float(recon.intrinsics[0].hfov)
    measured, update = MeasuredMap.empty(cfg.voxel_m, cfg.max_map_points).add(
        first.cloud_in_world(), first.origin
    )
    imagined_from = measured.points  # the frame the route was imagined from: its cold calibrations fit it
    iterations: list[Iteration] = []
    executed: list[Execution] = []
    previous: Calibration | None = None
    command: Trajectory | None = None  # what is being executed, time from 0
    done_on_command = 0.0  # how far along ``command`` the robot has been commanded
    progress = 0
    goal, goal_mode = np.zeros(3), route_start[-1].mode
    decision = Decision("continue", "")
    advance = RouteProgress()  # how far along the route the robot has come (mission.progress)
    collision = False
    state = first.state
    map_s = 0.0  # wall time of the map updates since the last iteration
    last_end: FloatArray | None = None  # where the last command that was run to its end ended
    whole_route = False  # whether the command being executed plans the whole rest of the route
    spend = ReimaginationSpend(cfg.max_reimaginations, initial_videos=imagination.videos)
    looked: set[int] = set()  # the route progress at which the robot turned to look (once each)
    refinement = Refinement(cfg.refine_goal_m)  # where the goal refinement stands (mission.approach)
    while True:
        t_iter = time.perf_counter()
        t_begin = float(state.t)
        # 1. re-calibrate, move the route, plan from the commanded state
        stopping: Trajectory | None = None
        if command is not None and _off_command(command, done_on_command, state.position):
            command = None  # the robot went its own way: plan from where it is
        if command is None:
            p_cmd, mode_cmd = state.position, state.mode
        else:  # plan from where the robot comes to rest on the path it is executing
            _, _, _, _, mode_now = state_at(command, done_on_command)
            stopping = brake(command, done_on_command, _deceleration(robot, mode_now))
            p_cmd, mode_cmd = stopping.position[-1], stopping.modes[-1]
        ahead = None
        if previous is not None:  # the route still ahead, in ``start``, where the last map put it
            route_now = previous.apply_points(route_start.positions)
            ahead = np.vstack(
                [transform_points(T_start_world, np.asarray(p_cmd)[None, :]), route_now[progress:]]
            )
        support = refinement.support(measured)
        recal = recalibrate(
            fused.points,
            transform_points(T_start_world, support),
            image_hfov,
            camera_hfov=imagination.camera_hfov,
            previous=previous if cfg.recalibrate == "warm" else None,
            options=calibration,
            focus=ahead,
            focus_radius=cfg.focus_m,
            frame=transform_points(T_start_world, imagined_from),
        )
        t_cal = time.perf_counter()
        notes: list[str] = []
        voiding = "; ".join(str(w) for w in recal.calibration.warnings if w.must_not_use)
        holds_goal = refinement.holds_goal
        refinement, back = refinement.calibrated(recal.calibration.must_not_use)
        if back is not None:  # the refined route is not flown on a voided calibration
            notes.append(back.note(voiding))
            imagination, T_world_start, fused = back.imagination, back.T_world_start, back.fused
            route_start, image_hfov, progress = back.route_start, back.image_hfov, back.progress
            T_start_world = invert_transform(T_world_start)
            previous = back.calibration
            imagined_from = back.frame
        if recal.calibration.must_not_use and previous is not None:
            notes.append(f"re-calibration voided ({voiding}); the last calibration is kept")
        else:
            if recal.calibration.must_not_use:
                notes.append(f"the first calibration is voided ({voiding}); used for want of another")
            previous = recal.calibration
        cal = previous if previous is not None else recal.calibration
        route_world = cal.apply_waypoints(route_start).transformed(T_world_start, Frame.WORLD)
        goal, goal_mode = route_world[-1].position, route_world[-1].mode
        remaining, progress = remaining_waypoints(route_world, p_cmd, mode_cmd, progress)
        if cfg.loop == "closed":
            ahead_wps = ground_on_map(
                Waypoints(remaining.frame, remaining.items[1:]), measured.points, robot.ride_height
            )
            remaining = Waypoints(remaining.frame, (remaining[0], *ahead_wps.items))
            goal = remaining[-1].position  # the route's end, on the measured ground when rolling
        imagined_pts = transform_points(T_world_start, cal.apply_points(fused.points))
        if cfg.loop == "closed":  # an object goal's stop in front of the object once it is measured
            remaining, stop_note = refine_stop(remaining, route_world, measured.points, imagined_pts, robot)
            if stop_note is not None:
                notes.append(stop_note)
                goal = remaining[-1].position
        if cfg.loop == "closed":  # (not near the robot: the ToF's blind zone in front of it)
            near_robot = np.hypot(*(imagined_pts[:, :2] - np.asarray(p_cmd)[:2]).T) < BLIND_ZONE_M
            imagined_pts = np.vstack(
                [
                    imagined_pts[near_robot],
                    unmeasured(imagined_pts[~near_robot], measured.points, IMAGINED_GAP_M),
                ]
            )
            imagined_pts = not_hidden(imagined_pts, measured, robot)  # the planner keeps clear of it
        imagined_world = PointCloud(imagined_pts, {}, Frame.WORLD)
        recent = measured.recent(cfg.plan_frames) if cfg.plan_frames else measured
        args = (recent, remaining, imagined_world, robot, cfg, mode_cmd, command, notes)
        result, error, covered = _plan(*args, nearest=progress in looked)
        if result is not None:
            whole_route = covered == len(remaining)
        if result is not None and covered < len(remaining):
            notes.append(
                f"planned {covered - 1} of the {len(remaining) - 1} waypoints ahead "
                f"(the rest could not be planned yet: {error})"
            )
            error = None
        t_plan = time.perf_counter()
        braking = 0.0
        no_plan: str | None = None
        if result is not None:
            command = result.trajectory if stopping is None else join(stopping, result.trajectory)
            # (a connector joins the stop to where the planner moved its start, a few cm away)
            braking = 0.0 if stopping is None else float(stopping.t[-1])
            done_on_command = 0.0
        elif command is not None and _free_ahead(command, done_on_command, measured, robot):
            notes.append(f"replan failed ({error}); the executing plan is kept")
        else:
            no_plan = error or "planning failed"
        if no_plan is not None and cfg.loop == "closed":  # turn to see the route ahead, then replan
            look = _look(remaining, p_cmd, mode_cmd, state, stopping, robot, progress, looked)
            if look is not None:
                notes.append(f"no plan ({no_plan}); turned in place toward the route ahead to see it")
                command = look if stopping is None else join(stopping, look)
                braking = 0.0 if stopping is None else float(stopping.t[-1])
                done_on_command, whole_route, no_plan = 0.0, False, None
        seconds = {"map_update_s": map_s, "calibrate_s": t_cal - t_iter, "plan_s": t_plan - t_cal}
        advance = advance.update(*along(route_world.positions, p_cmd), spend.count)
        stuck = advance.stuck(cfg.stall_iterations) if cfg.loop == "closed" and no_plan is None else None
        # 1b. re-imagine instead of executing when this imagination no longer serves
        voided = (voiding or "must not use") if recal.calibration.must_not_use else None
        if voided is not None and holds_goal:  # a refined goal is not re-imagined away
            voided = None
        why = why_reimagine(no_plan, voided, stuck) if cfg.loop == "closed" else None
        if (why is None or refinement.arrived) and cfg.loop == "closed" and refinement.due(
            position=p_cmd, goal=goal, imagined_from=T_world_start[:3, 3], spend=spend,
            iterations_left=cfg.max_iterations - len(iterations), same_mode=mode_cmd is goal_mode,
        ):  # fmt: skip
            why = REFINE_REASON
            replaced = (imagination, T_world_start, fused, route_start, image_hfov, previous, progress)
            refinement = refinement.made(Fallback(*replaced, imagined_from))
        else:
            refinement = refinement.passed()
        reimagined = None
        if why is not None and spend.left == 0:
            if no_plan is not None:
                no_plan = f"{no_plan}; {spend.exhausted()}"
            elif spend.count and previous is not None and previous.must_not_use:
                # a re-imagined route whose own calibration is voided is not flown on it
                no_plan = f"the re-imagined route's calibration is voided ({voided}); {spend.exhausted()}"
            else:
                notes.append(f"{why}; {spend.exhausted()}")
        elif why is not None:
            reimagined = reimagine_here(
                world, imaginer, instruction, stopping=stopping, measured=measured, state=state,
                iteration=len(iterations), reason=why, executed=executed,
            )  # fmt: skip
            spend = spend.plus(reimagined.record)
            state, measured, update = reimagined.state, reimagined.measured, reimagined.update
            collision, command, done_on_command = reimagined.collision, None, 0.0
            seconds["reimagine_s"] = reimagined.record.seconds
            if (new := reimagined.record.route) is not None:  # the new route replaces the rest
                imagination, T_world_start, fused = new.imagination, new.T_world_start, new.fused
                route_start, image_hfov = new.route_start, new.image_hfov
                T_start_world = invert_transform(T_world_start)
                imagined_from = measured.recent(1).points  # the frame it was imagined from
                previous, progress, last_end, whole_route, no_plan = None, 0, None, False, None
                refinement = refinement.rerouted()
            else:
                notes.append(f"re-imagination failed: {reimagined.record.error}")
                refinement, was_refinement = refinement.failed()
                if was_refinement:
                    notes.append("the goal refinement failed; the goal and route from before it are kept")
        # 2. execute to the next decision point, observing on the way
        until, stopped_by = 0.0, "no plan"
        executing: Trajectory | None = None
        requested = stop() if stop is not None else None
        if requested is not None:
            stopped_by = "stop requested"
        elif stuck is not None:  # re-imagined, or stops below: the plans get no further
            stopped_by = "no progress"
        elif no_plan is None and command is not None:
            t_exec = time.perf_counter()
            remaining_cmd = tail(command, done_on_command) if done_on_command > 0 else command
            executing = remaining_cmd
            if cfg.loop == "open":
                target = float(remaining_cmd.t[-1])
            else:
                target = decision_time(remaining_cmd, cfg.horizon_m, cfg.horizon_s, SETTLE_S)
            until, stopped_by, measured, update, state, collision, map_s = _execute(
                world, remaining_cmd, target, cfg, measured, robot, executed
            )
            done_on_command += until
            seconds["execute_s"] = time.perf_counter() - t_exec
        if reimagined is not None:
            stopped_by = "re-imagination"
        seconds["iteration_s"] = seconds["map_update_s"] + seconds["calibrate_s"] + seconds["plan_s"]
        record = Iteration(
            len(iterations),
            t_begin,
            np.asarray(p_cmd, dtype=np.float64),
            mode_cmd,
            update,
            recal,
            remaining,
            result,
            error,
            executing,
            braking,
            until,
            stopped_by,
            seconds,
            tuple(notes),
            reimagination=None if reimagined is None else reimagined.record,
            reimaginations=spend,
        )
        iterations.append(record)
        if on_iteration is not None:
            on_iteration(record)
        # 3. what next
        finished = command is not None and done_on_command >= float(command.t[-1]) - 1e-6
        stalled = False
        if finished and command is not None and whole_route:  # partial plans end short by design
            end = command.position[-1]
            stalled = last_end is not None and float(np.linalg.norm(end - last_end)) < STALL_M
            last_end = end
        robot_s = float(state.t)
        if requested is None and stop is not None:
            requested = stop()
        halted = executed[-1].stopped if executing is not None and not collision else None
        decision = decide(
            finished=finished,
            goal_offset=np.asarray(state.position) - goal,
            mode_ok=state.mode is goal_mode,
            tolerance=cfg.goal_tolerance_m,
            collision=collision,
            iterations=len(iterations),
            robot_s=robot_s,
            wall_s=time.perf_counter() - started,
            config=cfg,
            no_plan=no_plan,
            stalled=stalled,
            requested=requested,
            halted=halted,
            no_progress=None if stuck is None or reimagined is not None else f"{stuck}; {spend.exhausted()}",
        )
        if decision.action == "reached" and cfg.loop == "closed" and refinement.due(
            position=state.position, goal=goal, imagined_from=T_world_start[:3, 3], spend=spend,
            iterations_left=cfg.max_iterations - len(iterations), arrived=True,
        ):  # fmt: skip
            refinement = refinement.arrive()  # at the calibrated goal: refine it from here before it counts
            decision = Decision("continue", f"{decision.reason}; refine the goal from here")
        if decision.action != "continue" or cfg.loop == "open":
            if decision.action == "continue":
                decision = Decision("stop", "the open loop plans once")
            break
    return MissionResult(
        cfg,
        tuple(iterations),
        tuple(executed),
        decision,
        np.asarray(goal),
        goal_mode,
        T_world_start,
        imagination,
        measured,
        time.perf_counter() - started,
        reimaginations=spend.count,
        reimagination=spend,
    )


def _plan(
    measured: MeasuredMap,
    waypoints: Waypoints,
    imagined: PointCloud,
    robot: RobotConfig,
    cfg: MissionConfig,
    mode: Mode,
    warm: Trajectory | None = None,
    notes: list[str] | None = None,
    nearest: bool = False,
) -> tuple[PlanResult | None, str | None, int]:
    """Plan through ``waypoints`` on the measured map (with its viewpoints and the calibrated
    imagination). When the whole rest of the route cannot be planned yet (it runs beyond what is
    measured), plan to an earlier waypoint of it: the robot goes as far as it can see and replans
    from there (the closed loop only: the open loop plans the whole route or nothing). Returns the
    plan (None, with the first failure's message, when none worked) and how
    many of the waypoints it covers. ``warm``: the trajectory being executed, the replan's warm
    start (the planner follows it where it still fits). In the closed loop a failed plan is tried
    once more with the floor the rays saw empty above (:func:`~tadreamer.mission.floor.seen_floor`;
    its note goes to ``notes``). ``nearest``: down to the next waypoint (:func:`_prefix_lengths`)."""
    n = len(waypoints)
    first_error: str | None = None
    tried: list[str] = []
    builds = MapBuilds(measured, imagined, robot)  # a prefix selecting what the route did: its map
    for count in _prefix_lengths(n, nearest) if cfg.loop == "closed" else [n]:
        wps = Waypoints(waypoints.frame, waypoints.items[:count])
        try:
            world_map = builds.build(wps.positions, wps[0].position if mode is Mode.GROUND else None)
            if cfg.loop == "closed":  # a failed plan is tried again on the floor seen empty above
                args = (world_map, measured, wps, imagined, robot, cfg.modes, mode, warm, notes)
                return plan_with_seen_floor(*args, builds=builds), first_error, count
            return plan(world_map, wps, robot, modes=cfg.modes, warm_start=warm), first_error, count
        except TadreamerError as exc:
            first_error = first_error or str(exc)
            tried.append(f"{count - 1} waypoints ahead: {exc}")
    return None, (first_error or "") + ("; shorter: " + " | ".join(tried[1:]) if len(tried) > 1 else ""), 0


def _prefix_lengths(n: int, nearest: bool = False) -> list[int]:
    """The whole route, then about two thirds, one half and one third of it (at least 2
    waypoints, the first the robot's own); with ``nearest`` (the robot has turned to look from
    here already) then the next two waypoints and the next one: a robot that sees only a few
    metres (grassland seed 6: the swell's crest 2.5 m ahead, the imagined ground beyond it 0.2 m
    too high) goes that far and looks again instead of re-imagining from where it stands (twice
    there, and then it stopped 11.62 m short)."""
    out = [n]
    for k in (*(math.ceil(frac * n) for frac in (2 / 3, 1 / 2, 1 / 3)), *((3, 2) if nearest else ())):
        if 2 <= k < out[-1]:
            out.append(k)
    return out


def unmeasured(points: FloatArray, measured: FloatArray, gap: float) -> FloatArray:
    """The ``points`` (N, 3) that no measurement contradicts: those with no measured point within
    ``gap`` (m, x-y), and those not above every measured point near them by more than
    :data:`PHANTOM_M` (where the map has returns, an imagined surface above them is not there;
    one at or below them only fills in what the sensor did not see, such as the floor just in
    front of the robot)."""
    if len(measured) == 0 or len(points) == 0:
        return points
    measured = near_xy(measured, points, gap)  # only these can be within ``gap`` of a point
    if len(measured) == 0:
        return np.asarray(points, dtype=np.float64)
    # (an unbalanced tree builds in half the time; the 8 nearest are the same)
    tree = cKDTree(measured[:, :2], balanced_tree=False, compact_nodes=False)
    d, idx = tree.query(points[:, :2], k=8, distance_upper_bound=gap)
    near = np.isfinite(d)
    z = np.where(near, measured[np.minimum(idx, len(measured) - 1), 2], -np.inf).max(axis=1)
    phantom = near.any(axis=1) & (points[:, 2] > z + PHANTOM_M)
    return np.asarray(points[~phantom], dtype=np.float64)


def _look(
    remaining: Waypoints,
    position: FloatArray,
    mode: Mode,
    state: Any,
    stopping: Trajectory | None,
    robot: RobotConfig,
    progress: int,
    looked: set[int],
) -> Trajectory | None:
    """An in-place turn toward the route ahead (:mod:`tadreamer.mission.look`) when no plan was
    found, once per waypoint reached; None when already looked from here or already facing it."""
    target = look_target(remaining, position)
    if progress in looked or target is None:
        return None
    yaw = float(state.yaw) if stopping is None else float(stopping.yaw[-1])
    limits = robot.ground if mode is Mode.GROUND else robot.air
    turn = look_toward(position, yaw, target, mode, float(limits.max_yaw_rate))
    if turn is not None:
        looked.add(progress)
    return turn


def _deceleration(robot: RobotConfig, mode: Mode) -> float:
    """How hard the robot brakes at a decision point: most of its mode's acceleration limit."""
    limits = robot.ground if mode is Mode.GROUND else robot.air
    return BRAKE_FRACTION * float(limits.max_acceleration)


def _off_command(command: Trajectory, at: float, position: FloatArray) -> bool:
    """Whether the robot is farther than :data:`OFF_COMMAND_M` (x-y) from the command at ``at``."""
    p, _, _, _, _ = state_at(command, at)
    return float(np.hypot(*(np.asarray(position)[:2] - p[:2]))) > OFF_COMMAND_M


def _free_ahead(command: Trajectory, at: float, measured: MeasuredMap, robot: RobotConfig) -> bool:
    """Whether the command still has motion ahead and nothing measured lies on it."""
    if float(command.t[-1]) - at < MIN_AHEAD_S:
        return False
    ahead = tail(command, at)
    return len(contradictions(ahead, measured.points, robot.radius, robot.ride_height, STEP_M)) == 0


def _execute(
    world: World,
    command: Trajectory,
    target: float,
    cfg: MissionConfig,
    measured: MeasuredMap,
    robot: RobotConfig,
    executed: list[Execution],
) -> tuple[float, str, MeasuredMap, MapUpdate, Any, bool, float]:
    """Execute ``command`` up to ``target`` in steps of ``check_s``, observing after each step;
    stop early on a collision or when a new frame contradicts the command ahead. Returns how far it
    got, why it stopped, the grown map, the last update, the state, whether it collided and the
    wall seconds spent adding frames to the map."""
    done = 0.0
    map_s = 0.0
    update = MapUpdate(0, 0, 0, len(measured))
    stopped_by = "horizon"
    state = None
    step = math.inf if cfg.loop == "open" else cfg.check_s
    while True:
        until = min(target, done + step)
        piece = tail(command, done) if done > 0 else command
        execution = world.execute(piece, until - done)
        executed.append(execution)
        state = execution.final
        done = until
        if execution.stopped is not None:  # a collision, or the world's own reason (a recording's end)
            return done, execution.stopped, measured, update, state, execution.stopped == "collision", map_s
        seen: Sensing = world.observe()
        points = seen.cloud_in_world()
        t0 = time.perf_counter()
        measured, update = measured.add(points, seen.origin)
        map_s += time.perf_counter() - t0
        if done >= target - 1e-9:
            if target >= float(command.t[-1]) - 1e-9:
                stopped_by = "end of plan"
            break
        ahead = tail(command, done)
        if len(contradictions(ahead, points, robot.radius, robot.ride_height, STEP_M)):
            stopped_by = "new geometry on the plan ahead"
            break
    return done, stopped_by, measured, update, state, False, map_s
