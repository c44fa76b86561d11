"""The ground-truth verdict of a run on a simulated observation, in the terms of ``bench pipeline``.

A simulated observation folder carries ``scenario.json`` (``source: sim``, the scenario's name):
the exact world is known, so a run can be judged against it rather than against the planner's own
map. :func:`sim_judge` returns the judge the CLI hands to :func:`tadreamer.pipeline.run_pipeline`
for such an observation (the pipeline never imports the simulator); on real data it returns None.

The record (run.json ``verdict``) has the keys of :func:`tadreamer.experiments.pipeline_bench.judge_run`:
``reached``, ``collision_free``, ``modes`` (checks), ``goal_error_m`` (the trajectory's end against
the true route's end, m), plus ``success`` (all three), ``goal_tolerance_m``, ``planned_modes``,
``expected_modes``, ``scenario`` and ``source: sim``. A run that planned nothing has not reached.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from tadreamer.errors import TadreamerError
from tadreamer.io.atomic import read_json
from tadreamer.report.html import verdict_status

__all__ = ["GOAL_TOLERANCE_M", "describe", "judge_sim_run", "sim_judge", "sim_scenario", "verdict_status"]

#: As ``bench pipeline``'s default: the end within this of the true goal (x–y, and in height).
GOAL_TOLERANCE_M = 0.5

Judge = Callable[[Path], Mapping[str, Any]]


def sim_scenario(observation: Path) -> str | None:
    """The scenario a simulated observation folder was rendered from (its ``scenario.json``), or
    None for a real one."""
    path = Path(observation) / "scenario.json"
    if not path.is_file():
        return None
    try:
        data = read_json(path)
    except TadreamerError:
        return None
    if not isinstance(data, dict) or data.get("source") != "sim" or not isinstance(data.get("name"), str):
        return None
    return str(data["name"])


def sim_judge(observation: Path | None) -> Judge | None:
    """The ground-truth judge for a run on ``observation`` (a folder), or None when it is not
    simulated (or is not a folder: a bag or images are real data)."""
    if observation is None or sim_scenario(Path(observation)) is None:
        return None
    return judge_sim_run


def judge_sim_run(run: Path) -> dict[str, Any]:
    """The verdict of the run folder ``run`` against the scenario named in its
    ``observation/scenario.json`` (see the module docstring)."""
    from tadreamer.experiments.pipeline_bench import BenchOptions, judge_run
    from tadreamer.sim.scenarios import get_scenario

    name = sim_scenario(Path(run) / "observation")
    if name is None:
        raise TadreamerError(f"{run}/observation is not a simulated observation (no scenario.json)")
    expected = [m.value for m in get_scenario(name).expected_modes]
    record: dict[str, Any] = {
        "source": "sim",
        "scenario": name,
        "goal_tolerance_m": GOAL_TOLERANCE_M,
        "expected_modes": expected,
    }
    if (
        not (Path(run) / "plan" / "trajectory.json").is_file()
        or not (Path(run) / "plan" / "waypoints.json").is_file()
    ):
        return {
            **record,
            "reached": False,
            "collision_free": None,
            "modes": None,
            "goal_error_m": None,
            "success": False,
            "planned_modes": None,
            "note": "no trajectory was planned",
        }
    checks, figures = judge_run(name, Path(run), BenchOptions(goal_tolerance_m=GOAL_TOLERANCE_M))
    return {
        **record,
        "reached": checks["reached"],
        "collision_free": checks["collision_free"],
        "modes": checks["modes"],
        "goal_error_m": round(float(figures["goal_error_m"]), 4),
        "success": all(checks.values()),
        "planned_modes": figures["modes"],
        "exact_min_clearance_m": round(float(figures["exact_min_clearance_m"]), 4),
        "waypoint_error_m": round(float(figures["waypoint_error_m"]), 4),
    }


def describe(verdict: Mapping[str, Any]) -> str:
    """The verdict as one sentence for a summary line."""
    tol = verdict.get("goal_tolerance_m", GOAL_TOLERANCE_M)
    if verdict.get("goal_error_m") is None:
        return f"goal not reached: {verdict.get('note', 'no trajectory')}"
    parts = [
        f"{'goal reached' if verdict.get('reached') else 'goal MISSED'}: the end is "
        f"{float(verdict['goal_error_m']):.2f} m from the true goal (tolerance {tol} m)",
        "collision-free" if verdict.get("collision_free") else "COLLIDES with the true scene",
        (
            "modes as expected"
            if verdict.get("modes")
            else f"modes {'→'.join(verdict.get('planned_modes') or [])} where "
            f"{'→'.join(verdict.get('expected_modes') or [])} was expected"
        ),
    ]
    return "; ".join(parts)
