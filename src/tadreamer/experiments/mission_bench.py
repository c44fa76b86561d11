"""Missions over the simulated scenarios, seeds and loops, judged against the exact world.

One cell = one (scenario, seed, loop): a :class:`~tadreamer.sim.world.SimWorld` of the scenario
(or of a dynamic variant, :data:`~tadreamer.sim.world.DYNAMIC_VARIANTS`: an obstacle enters the
route after the start)
(sensor noise, odometry drift and tracking errors from the seed), the sim imaginer (one candidate
of the imagination model, seed ``seed``) and the mission loop, ``closed`` (re-observe, re-calibrate,
replan) or ``open`` (one plan on the first frame, executed to its end by the same tracking model).
The judge reads the robot's *true* path, never the planner's map:

- ``reached``: the true path ends within ``goal_tolerance_m`` of the true route's end,
  horizontally and vertically;
- ``collision_free``: no true sample within the robot's radius of a non-ground primitive, and no
  flying sample that close to the ground (the world stops the robot at a collision);
- ``modes_ok``: the run-length modes of the true path are the scenario's expected sequence;
- ``success`` = all three.

:func:`run_cell` is a pure function of its arguments returning plain data, so cells run in any
order, in other processes or on Ray (:mod:`tadreamer.experiments.executor`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.experiments.bench_context import load_average, machine, started_utc

if TYPE_CHECKING:
    from tadreamer.experiments.executor import Executor, Outcome

__all__ = [
    "CELL_FIELDS",
    "LOOPS",
    "MissionBench",
    "MissionBenchOptions",
    "judge",
    "robot_for",
    "run_cell",
    "run_mission_bench",
]

LOOPS = ("closed", "open")
#: The fields of one cell, exactly.
CELL_FIELDS = (
    "scenario",
    "seed",
    "loop",
    "success",
    "reached",
    "collision_free",
    "modes_ok",
    "goal_error_m",
    "iterations",
    "recalibrations",
    "reimaginations",
    "videos",
    "seconds",
    "max_iteration_s",
)


@dataclass(frozen=True)
class MissionBenchOptions:
    """What every cell runs with: the judge's goal tolerance, the mission's settings as
    ``[mission]`` keys (``mission``), and where to keep each cell's run folder (None: nowhere)."""

    goal_tolerance_m: float = 0.5
    mission: tuple[tuple[str, Any], ...] = ()
    keep: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"goal_tolerance_m": self.goal_tolerance_m, "mission": dict(self.mission), "keep": self.keep}


def run_cell(
    scenario: str, seed: int, loop: str, options: MissionBenchOptions | None = None
) -> dict[str, Any]:
    """One mission in simulation, judged (see the module docstring); the cell's dict of
    :data:`CELL_FIELDS`. With ``options.keep`` the run folder is ``keep/<scenario>-seed<seed>-<loop>/``."""
    from tadreamer.mission import MissionConfig

    if loop not in LOOPS:
        raise ValidationError(f"loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    opts = options or MissionBenchOptions()
    started = time.perf_counter()
    config = MissionConfig.from_dict({**dict(opts.mission), "loop": loop})
    run = Path(opts.keep) / f"{scenario}-seed{seed}-{loop}" if opts.keep else None
    result, checks, goal_error = simulated_mission(
        scenario, seed, config, run, tolerance=opts.goal_tolerance_m
    )
    secs = result.iteration_seconds()
    return {
        "scenario": scenario,
        "seed": int(seed),
        "loop": loop,
        "success": all(checks.values()),
        **checks,
        "goal_error_m": goal_error,
        "iterations": len(result.iterations),
        "recalibrations": result.recalibrations,
        "reimaginations": result.reimaginations,
        "videos": result.videos,
        "seconds": time.perf_counter() - started,
        "max_iteration_s": max(secs) if secs else 0.0,
    }


def simulated_mission(
    scenario: str,
    seed: int,
    config: Any,
    run: Path | None = None,
    on_iteration: Callable[[Any], None] | None = None,
    tolerance: float = 0.5,
    imaginer: Any = None,
) -> tuple[Any, dict[str, bool], float]:
    """The mission ``config`` in ``scenario``'s simulated world from ``seed``: the result, the
    judge's checks (``tolerance``: the judge's, 0.5 m as the issue's; the loop aims at its own
    ``goal_tolerance_m``) and the goal error (m). With ``run``, its files go there as the mission goes
    (``observation/``, ``mission/``; plus ``mission/truth.json``, the true path, ``source: sim``).
    ``imaginer``: the loop's Imaginer (default: the sim imaginer of the scenario from ``seed``)."""
    from tadreamer.io.atomic import write_json_atomic
    from tadreamer.mission import run_mission
    from tadreamer.mission.files import write_first_observation, write_iteration, write_result
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.world import SimImaginer, SimWorld, dynamic_variant, split_variant

    base, variant = split_variant(scenario)
    sc, arrivals = dynamic_variant(variant) if variant else (get_scenario(base), ())
    world = SimWorld(sc, seed, arrivals=arrivals)
    if imaginer is None:  # re-imagines from the true pose, in the world as it is
        imaginer = SimImaginer(sc, seed, world=world)
    first_seen: list[Any] = []
    observe = world.observe

    def observe_first() -> Any:  # the first observation goes to RUN/observation/ as well
        seen = observe()
        if run is not None and not first_seen:
            first_seen.append(seen)
            write_first_observation(run / "observation", seen, sc.instruction, world.config.camera.intrinsics)
        return seen

    def record(it: Any) -> None:
        if run is not None:
            write_iteration(run, it)
        if on_iteration is not None:
            on_iteration(it)

    if run is not None:
        run.mkdir(parents=True, exist_ok=True)
    world.observe = observe_first  # type: ignore[method-assign]
    robot = robot_for(sc, world.config)  # the planner keeps the world's tracking bounds clear too
    result = run_mission(world, imaginer, sc.instruction, robot, config, on_iteration=record)
    checks, goal_error = judge(world, tolerance)
    if run is not None:
        truth = world.truth()
        verdict = {
            **checks,
            "success": all(checks.values()),
            "goal_error_m": goal_error,
            "true_goal": [float(v) for v in sc.route.positions[-1]],  # for the report (★)
            "expected_modes": [m.value for m in sc.expected_modes],
        }
        write_result(
            run, result, {"source": "sim", "scenario": scenario, "seed": int(seed), "judge": verdict}
        )
        samples = [
            {"t": float(t), "position": [float(v) for v in p], "mode": m.value}
            for t, p, m in zip(truth.t, truth.position, truth.modes, strict=True)
        ]
        write_json_atomic(
            run / "mission" / "truth.json",
            {"source": "sim", "frame": "world", "samples": samples},
            indent=None,
        )
    return result, checks, goal_error


def robot_for(
    scenario: Any, world: Any = None, table: dict[str, Any] | None = None, source: str | None = None
) -> Any:
    """The scenario's robot (radius, ride height = camera height, body height), as the demo's;
    with ``world`` (a :class:`~tadreamer.sim.world.SimWorldConfig`) its tracking bounds too
    (``ground.tracking_error`` = the lateral error, ``air.tracking_error`` = the position error),
    so that the plan keeps them clear (:mod:`tadreamer.planning.clearance`); without, none (the
    planner's default). ``table`` (a run config's ``[plan.robot]``, read from ``source``) goes over
    all of it key by key; an error names ``source`` and ``plan.robot.KEY``. The ROS node and a bag
    replay plan for :func:`tadreamer.cli.replay.config_robot` (stated default bounds)."""
    from tadreamer.planning import robot_config_from_dict

    r = float(scenario.robot_radius)
    data: dict[str, Any] = {"radius": r, "ride_height": float(scenario.camera_height), "body_height": 2 * r}
    if world is not None:
        data["ground"] = {"tracking_error": float(world.lateral_error_m)}
        data["air"] = {"tracking_error": float(world.air_error_m)}
    if table:
        return robot_config_from_dict(_merged(data, table), source, prefix="plan.robot")
    return robot_config_from_dict(data)


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on ``base``, tables merged key by key (a TOML table over the defaults)."""
    out = dict(base)
    for key, value in over.items():
        inner = out.get(key)
        out[key] = _merged(inner, value) if isinstance(inner, dict) and isinstance(value, dict) else value
    return out


def judge(world: Any, tolerance: float) -> tuple[dict[str, bool], float]:
    """``reached``, ``collision_free``, ``modes_ok`` of ``world``'s true path, and the goal error (m)."""
    from tadreamer.sim.scenarios import mode_sequence
    from tadreamer.types import Mode

    sc = world.scenario
    truth = world.truth()
    P = truth.position
    goal = sc.route.positions[-1]
    end = P[-1]
    air = np.array([m is Mode.AIR for m in truth.modes])
    clearance = truth.clearance  # against the world as it was at each sample (dynamic variants)
    above = sc.scene.height_above_ground(P)
    r = float(sc.robot_radius)
    checks = {
        "reached": bool(
            np.linalg.norm(end[:2] - goal[:2]) <= tolerance and abs(end[2] - goal[2]) <= tolerance
        ),
        "collision_free": bool(not world.collided and clearance.min() >= r and (~air | (above >= r)).all()),
        "modes_ok": mode_sequence(truth.modes) == tuple(sc.expected_modes),
    }
    return checks, float(np.linalg.norm(end - goal))


@dataclass(frozen=True)
class MissionBench:
    """Every cell, the options and the context the numbers were taken in."""

    cells: tuple[dict[str, Any], ...]
    options: MissionBenchOptions
    started_utc: str
    machine: str
    load: tuple[float, float, float]
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": "sim",
            "benchmark": "mission",
            "started_utc": self.started_utc,
            "machine": self.machine,
            "load_average": list(self.load),
            "seconds": self.seconds,
            "options": self.options.to_dict(),
            "cells": list(self.cells),
        }

    def to_markdown(self) -> str:
        """Per scenario and loop: successes, checks, goal error, iterations, the slowest iteration."""
        lines = [
            "| scenario | loop | success | reached / collision-free / modes | goal error (m) | iterations "
            "| max iteration (s) | seconds |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name in dict.fromkeys(c["scenario"] for c in self.cells):
            for loop in LOOPS:
                cells = [c for c in self.cells if c["scenario"] == name and c["loop"] == loop]
                if not cells:
                    continue
                counts = "/".join(
                    str(sum(c[k] for c in cells)) for k in ("reached", "collision_free", "modes_ok")
                )
                lines.append(
                    f"| {name} | {loop} | {sum(c['success'] for c in cells)}/{len(cells)} | {counts} | "
                    f"{np.mean([c['goal_error_m'] for c in cells]):.2f} | "
                    f"{np.mean([c['iterations'] for c in cells]):.1f} | "
                    f"{max(c['max_iteration_s'] for c in cells):.1f} | "
                    f"{np.mean([c['seconds'] for c in cells]):.0f} |"
                )
        lines.append("")
        for loop in LOOPS:
            cells = [c for c in self.cells if c["loop"] == loop]
            if cells:
                lines.append(
                    f"- {loop} loop: {sum(c['success'] for c in cells)}/{len(cells)} succeeded, "
                    f"{sum(not c['collision_free'] for c in cells)} collided"
                )
        lines.append("")
        lines.append(
            f"Seeds {sorted({c['seed'] for c in self.cells})}; simulated (tadreamer.sim); {self.machine}; "
            f"load average {self.load[0]:.1f} at the start; {self.started_utc}."
        )
        return "\n".join(lines) + "\n"


def run_mission_bench(
    scenarios: Sequence[str],
    seeds: Sequence[int],
    loops: Sequence[str] = LOOPS,
    options: MissionBenchOptions | None = None,
    progress: Callable[[str], None] | None = None,
    executor: Executor | None = None,
) -> MissionBench:
    """Every (scenario, seed, loop) cell through ``executor`` (default in-process, in order)."""
    from tadreamer.experiments.executor import SerialExecutor, Task

    bad = [lp for lp in loops if lp not in LOOPS]
    if bad or not loops:
        raise ValidationError(f"unknown or no loops {bad}; expected some of: {', '.join(LOOPS)}")
    opts = options or MissionBenchOptions()
    say = progress or (lambda _line: None)
    stamp, load = started_utc(), load_average()
    started = time.perf_counter()
    tasks = [
        Task(run_cell, (name, seed, loop, opts), name=f"{name}-seed{seed}-{loop}")
        for name in scenarios
        for seed in seeds
        for loop in loops
    ]

    def done(outcome: Outcome[dict[str, Any]]) -> None:
        if outcome.ok and outcome.value is not None:
            c = outcome.value
            verdict = "success" if c["success"] else "FAILED"
            say(
                f"{c['scenario']} seed {c['seed']} {c['loop']}: {verdict}, "
                f"goal error {c['goal_error_m']:.2f} m, "
                f"{c['iterations']} iterations, {c['seconds']:.0f} s"
            )
        else:
            say(f"{outcome.name}: ERROR {outcome.error}")

    outcomes = (executor or SerialExecutor()).run(tasks, on_result=done)
    cells = tuple(o.unwrap() for o in outcomes)
    return MissionBench(cells, opts, stamp, machine(), load, time.perf_counter() - started)
