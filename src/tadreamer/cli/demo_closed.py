"""`tadreamer demo` (the default, ``--loop closed``): the closed-loop mission in the demo scenario's
simulated world (observe, re-calibrate, replan as the map grows), its files and report in the run
folder, the loop's outcome and the ground-truth verdict on the terminal, reached or missed.
Everything it writes is simulated."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from tadreamer.cli.common import Steps, console, err_console

__all__ = ["closed_demo", "mission_line", "run_verdict"]


def closed_demo(scenario: str, target: Path, *, seed: int, quiet: bool, show_config: bool) -> None:
    """Run the mission of ``scenario`` from ``seed`` into ``target`` and print its outcome: the
    loop's decision, the report and the ground-truth verdict, whether the goal was reached or not
    (a demo that misses still exits 0, as the one-shot demo does; `tadreamer mission` exits 1)."""
    from tadreamer.cli.outcome import print_verdict
    from tadreamer.errors import TadreamerError
    from tadreamer.experiments.mission_bench import simulated_mission
    from tadreamer.io.atomic import staged_directory
    from tadreamer.mission import MissionConfig
    from tadreamer.report.html import write_report

    _check_target(target)
    config = MissionConfig()
    if show_config:
        err_console.print("effective config:", markup=False, highlight=False)
        err_console.print(json.dumps({"mission": config.to_dict()}, indent=2), markup=False, highlight=False)
    steps = Steps(f"closed-loop mission on {scenario} (simulated)", config.max_iterations, quiet=quiet)
    with staged_directory(target) as tmp, steps:

        def show(it: Any) -> None:
            plan = "planned" if it.plan is not None else "no plan"
            steps.line(f"iteration {it.index}: t={it.t:.1f} s, {plan}, {it.stopped_by}")
            steps.advance(1)

        result, _, _ = simulated_mission(scenario, seed, config, tmp, show)
    try:
        report = str(write_report(target))
    except TadreamerError as exc:  # the mission's files are written; say why the report is not
        report = f"not written ({exc})"
    summary = json.loads((target / "mission" / "summary.json").read_text(encoding="utf-8"))
    console.print(mission_line(scenario, seed, result), markup=False, highlight=False)
    console.print(f"report: {report}", markup=False, highlight=False)
    console.print("simulated: the world, its sensors and the imagination (tadreamer.sim)", markup=False)
    print_verdict(run_verdict(summary, target))


def mission_line(scenario: str, seed: int, result: Any) -> str:
    """One line: how the loop ended (when it gave up, its reason cut to the terminal's width: the
    whole of it is in mission/summary.json) and what it spent."""
    from tadreamer.cli.outcome import short_reason

    spent = (
        f"{len(result.iterations)} iterations, {result.recalibrations} re-calibrations, "
        f"{result.reimaginations} re-imaginations, {result.seconds:.1f} s"
    )
    head = f"mission (closed loop, {scenario}, seed {seed}): "
    reason = result.decision.reason
    if result.decision.action != "reached":  # the loop gave up
        width = max(60, min(shutil.get_terminal_size((100, 24)).columns, 160))
        reason = "stopped: " + short_reason(reason, max(30, width - len(head) - len("stopped: ")))
    return f"{head}{reason}; {spent}"


def _check_target(target: Path) -> None:
    """A folder a closed-loop demo wrote may be replaced (it is the demo's own, made again from the
    seed); anything else that is there and not empty is refused (never overwritten): a one-shot
    demo's run folder (run.json) with the hint to resume it with --loop open."""
    from tadreamer.cli.common import preflight
    from tadreamer.io.atomic import OutputPathError

    summary = target / "mission" / "summary.json"
    if summary.is_file() and not (target / "run.json").exists():
        try:
            if json.loads(summary.read_text(encoding="utf-8")).get("source") == "sim":
                return
        except (OSError, ValueError, AttributeError):
            pass
    if (target / "run.json").is_file():
        problem = "holds a one-shot demo run (run.json): resume it with --loop open, or give another --out"
        raise OutputPathError(target, problem, "--out")
    if target.is_dir() and any(target.iterdir()):
        problem = "is not empty and not a closed-loop demo's folder: give another --out (it is kept)"
        raise OutputPathError(target, problem, "--out")
    preflight(folders={"--out": target})


def run_verdict(summary: dict[str, Any], target: Path) -> dict[str, Any] | None:
    """The mission's judge (summary.json) in run.json's verdict terms (``reached``,
    ``collision_free``, ``modes``, ``goal_error_m``, the mode sequences), for the summary line."""
    from tadreamer.experiments.verdict import GOAL_TOLERANCE_M

    judge = summary.get("judge")
    if not isinstance(judge, dict):
        return None
    truth_file = target / "mission" / "truth.json"
    modes: list[str] = []
    if truth_file.is_file():
        for s in json.loads(truth_file.read_text(encoding="utf-8")).get("samples", []):
            if not modes or modes[-1] != s.get("mode"):
                modes.append(str(s.get("mode")))
    return {
        "source": "sim",
        "reached": judge.get("reached"),
        "collision_free": judge.get("collision_free"),
        "modes": judge.get("modes_ok", judge.get("modes")),
        "goal_error_m": judge.get("goal_error_m"),
        "goal_tolerance_m": GOAL_TOLERANCE_M,
        "planned_modes": modes,
        "expected_modes": judge.get("expected_modes") or [],
    }
