"""The demo pipeline over the simulated scenarios and seeds, judged against each scenario's truth.

One cell = one (scenario, seed): the scenario's observation is simulated (sensor noise from the
seed), the whole pipeline runs with the sim backends (the imagine stage's root seed is the seed),
and the result is judged against the exact world, never the planner's own map:

- ``reached``: the trajectory ends within ``goal_tolerance_m`` of the true route's end (x–y
  distance, and within the same tolerance in height);
- ``collision_free``: the robot's sphere never reaches a non-ground primitive, and airborne samples
  stay at least the radius above the ground (as :func:`tadreamer.experiments.planner_missions.judge`);
- ``modes``: the trajectory's mode sequence is the scenario's expected one;
- ``success`` = all three.

Figures: the mean distance of the calibrated waypoints (``world``) from the true route at the same
video times, the goal error, imagine rounds (the main stage's and any corrective ones), feedback
attempts, and the wall time of every stage. :func:`run_cell` is a pure function of
``(scenario, seed, options)`` that returns plain data, so cells can run in any order, in other
processes, or on Ray.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tadreamer.experiments.bench_context import load_average, machine, started_utc

if TYPE_CHECKING:
    from tadreamer.experiments.executor import Executor, Outcome

__all__ = ["BenchOptions", "CellResult", "PipelineBench", "judge_run", "run_cell", "run_pipeline_bench"]

STAGE_NAMES = ("observation", "imagine", "reconstruct", "calibrate", "plan", "report")


@dataclass(frozen=True)
class BenchOptions:
    """What every cell runs with: the demo's camera (``width``, ``height``, ``fps``), ``candidates``
    per round, the goal tolerance, whether to write the report, and where to keep the runs
    (None: a temporary folder, removed after the cell); ``calibrate_method``: the pipeline's
    calibration (``ours``; a cheaper one such as ``global-median`` keeps tests of the bench's
    machinery fast, and compares what calibration does to the pipeline's success)."""

    width: int = 96
    height: int = 72
    fps: float = 8.0
    candidates: int = 5
    goal_tolerance_m: float = 0.5
    report: bool = False
    keep: str | None = None
    calibrate_method: str = "ours"

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class CellResult:
    """One (scenario, seed): the checks, the figures, the stage times, and the error if it failed."""

    scenario: str
    seed: int
    status: str
    success: bool
    checks: dict[str, bool] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    stage_s: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def run_cell(scenario: str, seed: int, options: BenchOptions | None = None) -> CellResult:
    """Simulate, run the whole pipeline and judge one scenario and seed (see the module docstring)."""
    from tadreamer.experiments.demo import demo_config, write_demo_observation
    from tadreamer.pipeline import PipelineError, run_pipeline

    opts = options or BenchOptions()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="tadreamer-bench-") as tmp:
        source = Path(tmp) / "observation"
        run = Path(opts.keep) / f"{scenario}-seed{seed}" if opts.keep else Path(tmp) / "run"
        write_demo_observation(scenario, source, seed=seed)
        camera = {"width": opts.width, "height": opts.height, "hfov_deg": 80.0, "fps": opts.fps}
        config = demo_config(
            scenario,
            source,
            run,
            seed=seed,
            camera=camera,
            **{
                "imagine.candidates": opts.candidates,
                "report.html": opts.report,
                "calibrate.method": opts.calibrate_method,
            },
        )
        error = None
        try:
            run_pipeline(config)
        except PipelineError as exc:
            error = str(exc)
        manifest = json.loads((run / "run.json").read_text(encoding="utf-8"))
        stage_s = {
            k: float(v["seconds"]) for k, v in manifest["stages"].items() if v.get("seconds") is not None
        }
        checks, figures = ({}, {}) if error else judge_run(scenario, run, opts)
    figures.update(_rounds(manifest))
    return CellResult(
        scenario=scenario,
        seed=seed,
        status=str(manifest.get("status")),
        success=error is None and bool(checks) and all(checks.values()),
        checks=checks,
        figures=figures,
        stage_s=stage_s,
        seconds=time.perf_counter() - started,
        error=error,
    )


def judge_run(name: str, run: Path, opts: BenchOptions) -> tuple[dict[str, bool], dict[str, Any]]:
    """The checks (reached, collision_free, modes) and figures of a finished run folder of scenario
    ``name``, against the scenario's exact world (see the module docstring)."""
    from tadreamer.io.trajectory import read_trajectory
    from tadreamer.io.waypoints import read_waypoints
    from tadreamer.sim.route import interpolate_route
    from tadreamer.sim.scenarios import get_scenario, mode_sequence
    from tadreamer.types import Mode

    scenario = get_scenario(name)
    doc = read_trajectory(run / "plan" / "trajectory.json")
    traj = doc.trajectory
    P = traj.position
    radius = float(doc.robot["radius"])
    scene = scenario.scene
    ground = np.array([m is Mode.GROUND for m in traj.modes])
    clearance = scene.obstacle_distance(P)
    above = scene.height_above_ground(P)
    goal = scenario.route.positions[-1]
    end = P[-1]
    waypoints = read_waypoints(run / "plan" / "waypoints.json")
    truth, _ = interpolate_route(scenario.route, waypoints.times)
    offsets = np.linalg.norm(waypoints.positions - truth, axis=1)
    tol = opts.goal_tolerance_m
    checks = {
        "reached": bool(np.linalg.norm(end[:2] - goal[:2]) <= tol and abs(end[2] - goal[2]) <= tol),
        "collision_free": bool(clearance.min() >= radius and (ground | (above >= radius)).all()),
        "modes": mode_sequence(traj.modes) == tuple(scenario.expected_modes),
    }
    figures = {
        "goal_error_m": float(np.linalg.norm(end - goal)),
        "waypoint_error_m": float(offsets.mean()),
        "waypoint_error_max_m": float(offsets.max()),
        "exact_min_clearance_m": float(clearance.min()),
        "modes": [m.value for m in mode_sequence(traj.modes)],
        "expected_modes": [m.value for m in scenario.expected_modes],
        "length_m": float(doc.metrics.get("length_m", math.nan)),
        "takeoffs": int(doc.metrics.get("takeoffs", 0)),
    }
    return checks, figures


def _rounds(manifest: dict[str, Any]) -> dict[str, Any]:
    stages = manifest.get("stages", {})
    rounds = int(stages.get("imagine", {}).get("rounds") or 0)
    corrective = [n for n in stages if n.startswith("feedback/imagine-")]
    rounds += sum(int(stages[n].get("rounds") or 0) for n in corrective)
    attempts = manifest.get("feedback", {}).get("attempts", [])
    return {
        "rounds": rounds,
        "corrective_rounds": len(corrective),
        "attempts": len(attempts),
        "rejected": [a.get("verdict") for a in attempts if a.get("verdict") != "accepted"],
        "generations": int(manifest.get("spend", {}).get("generations", 0)),
    }


# --------------------------------------------------------------------------- the whole table


@dataclass(frozen=True)
class PipelineBench:
    """Every cell, the options, and the context the numbers were taken in."""

    cells: tuple[CellResult, ...]
    options: BenchOptions
    started_utc: str
    machine: str
    load: tuple[float, float, float]
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": "sim",
            "benchmark": "pipeline",
            "started_utc": self.started_utc,
            "machine": self.machine,
            "load_average": list(self.load),
            "seconds": self.seconds,
            "options": self.options.to_dict(),
            "cells": [c.to_dict() for c in self.cells],
        }

    def to_markdown(self) -> str:
        """Per scenario (over its seeds): successes, checks, errors, rounds and stage times."""
        lines = [
            "| scenario | success | reached / collision-free / modes | waypoint error (m) | goal error (m) "
            "| rounds | attempts | imagine (s) | calibrate (s) | plan (s) | total (s) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        scenarios = list(dict.fromkeys(c.scenario for c in self.cells))
        for name in scenarios:
            cells = [c for c in self.cells if c.scenario == name]
            n = len(cells)
            ok = sum(c.success for c in cells)
            counts = "/".join(
                str(sum(bool(c.checks.get(k)) for c in cells)) for k in ("reached", "collision_free", "modes")
            )
            lines.append(
                f"| {name} | {ok}/{n} | {counts} | {_mean(cells, 'waypoint_error_m')} | "
                f"{_mean(cells, 'goal_error_m')} | {_mean(cells, 'rounds', 1)} | "
                f"{_mean(cells, 'attempts', 1)} | "
                f"{_stage(cells, 'imagine')} | {_stage(cells, 'calibrate')} | {_stage(cells, 'plan')} | "
                f"{np.mean([c.seconds for c in cells]):.1f} |"
            )
        total = sum(c.success for c in self.cells)
        lines.append("")
        lines.append(
            f"{total}/{len(self.cells)} cells succeeded; seeds "
            f"{sorted({c.seed for c in self.cells})}; simulated (tadreamer.sim, sim backends); "
            f"{self.machine}; load average {self.load[0]:.1f} at the start; {self.started_utc}."
        )
        failures = [c for c in self.cells if not c.success]
        if failures:
            lines.append("")
            lines.append("Cells that did not succeed:")
            lines.append("")
            for c in failures:
                why = c.error or ", ".join(k for k, v in c.checks.items() if not v)
                lines.append(f"- {c.scenario} seed {c.seed}: {why[:300]}")
        return "\n".join(lines) + "\n"


def _mean(cells: Sequence[CellResult], key: str, digits: int = 3) -> str:
    values = [float(c.figures[key]) for c in cells if isinstance(c.figures.get(key), int | float)]
    values = [v for v in values if math.isfinite(v)]
    return f"{np.mean(values):.{digits}f}" if values else "n/a"


def _stage(cells: Sequence[CellResult], stage: str) -> str:
    values = [c.stage_s[stage] for c in cells if stage in c.stage_s]
    return f"{np.mean(values):.1f}" if values else "n/a"


def run_pipeline_bench(
    scenarios: Sequence[str],
    seeds: Sequence[int],
    options: BenchOptions | None = None,
    progress: Callable[[str], None] | None = None,
    executor: Executor | None = None,
) -> PipelineBench:
    """Every (scenario, seed) cell, in that order, through ``executor`` (default: in-process, one
    after another; :mod:`tadreamer.experiments.executor`). The cells are the same wherever they run;
    ``progress`` gets a line as each finishes (in the order they finish)."""
    from tadreamer.experiments.executor import SerialExecutor, Task

    opts = options or BenchOptions()
    say = progress or (lambda _line: None)
    stamp, load = started_utc(), load_average()
    started = time.perf_counter()
    tasks = [
        Task(run_cell, (name, seed, opts), name=f"{name}-seed{seed}") for name in scenarios for seed in seeds
    ]

    def done(outcome: Outcome[CellResult]) -> None:
        if outcome.ok and outcome.value is not None:
            cell = outcome.value
            verdict = "success" if cell.success else f"FAILED ({cell.error or cell.checks})"
            say(f"{cell.scenario} seed {cell.seed}: {verdict} in {cell.seconds:.1f} s")
        else:
            say(f"{outcome.name}: ERROR {outcome.error}")

    outcomes = (executor or SerialExecutor()).run(tasks, on_result=done)
    cells = tuple(o.unwrap() for o in outcomes)  # a cell that raised is a bug: raise it, in order
    return PipelineBench(cells, opts, stamp, machine(), load, time.perf_counter() - started)
