"""`tadreamer demo`'s time (target, issue 22: <= 15 s wall on 2 cores): wall and CPU per part.

Runs ``tadreamer demo`` in this process (a fresh run folder each repetition) and prints where its
time goes, wall and CPU of this process (all its threads), then the totals and the load average.

- ``--loop closed`` (the demo's default): the loop's own work (re-calibrations, replans, map
  updates), the simulated world (``observe``: ToF cloud and RGB frame rendered from the true pose;
  ``execute``: the tracking model), the imaginations (the first and every re-imagination), the
  mission's files, the report; then the wall seconds of the loop's steps summed over the
  iterations (from each ``iteration.json``). The rest of the total is start-up and glue.
- ``--loop open``: per stage, also the CPU of the sim render workers (the live processes below
  this one: the forkserver and its workers, read from /proc, so Linux only).
  ``TADREAMER_SIM_WORKERS=1`` renders in threads of this process instead.

    python benchmarks/bench_demo.py [--loop closed|open] [--scenario red-box-2] [--repeat 2] [--json out.json]

A first repetition pays the imports (about 1 s CPU); later ones in the same process do not.

Wall times depend on what else the machine runs: state the load (printed) with every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def descendants_cpu() -> float:
    """User + system CPU seconds of every live descendant of this process (and of theirs)."""
    tick = os.sysconf("SC_CLK_TCK")
    table: dict[int, tuple[int, float]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        table[int(entry)] = (int(fields[1]), sum(int(f) for f in fields[11:15]) / tick)
    total, frontier = 0.0, {os.getpid()}
    while frontier:
        frontier = {pid for pid, (parent, _) in table.items() if parent in frontier}
        total += sum(table[pid][1] for pid in frontier)
    return total


#: The demo's other options, as `tadreamer demo` runs them.
FIXED: dict[str, Any] = {"seed": 0, "rerun": False, "show_config": False}


class Timers:
    """Wall and CPU seconds spent in wrapped callables, per part (nested parts are not subtracted)."""

    def __init__(self) -> None:
        self.parts: dict[str, dict[str, float]] = {}
        self._undo: list[tuple[Any, str, Any]] = []

    def wrap(self, owner: Any, name: str, part: str) -> None:
        original = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                entry = self.parts.setdefault(part, {"wall_s": 0.0, "cpu_s": 0.0, "calls": 0})
                entry["wall_s"] += time.perf_counter() - w0
                entry["cpu_s"] += time.process_time() - c0
                entry["calls"] += 1

        setattr(owner, name, timed)
        self._undo.append((owner, name, original))

    def restore(self) -> None:
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)


def run_closed_demo(scenario: str, out: Path) -> dict[str, Any]:
    """One closed-loop demo: wall and CPU per part (see the module docstring), and the totals."""
    import tadreamer.mission.files as files
    import tadreamer.mission.loop as loop
    import tadreamer.report.html as html
    from tadreamer.cli.demo import demo_command
    from tadreamer.sim.world import SimImaginer, SimWorld

    timers = Timers()
    timers.wrap(loop, "recalibrate", "loop: re-calibrations (cold and warm)")
    timers.wrap(loop, "_plan", "loop: replans (maps, plans, retries)")
    timers.wrap(loop.MeasuredMap, "add", "loop: map updates")
    timers.wrap(SimWorld, "observe", "world: observe (ToF + RGB render)")
    timers.wrap(SimWorld, "execute", "world: execute (tracking)")
    timers.wrap(SimImaginer, "imagine", "imagine (sim video + reconstruction)")
    for name in ("write_first_observation", "write_iteration", "write_result"):
        timers.wrap(files, name, "mission files")
    timers.wrap(html, "write_report", "report")
    w0, c0 = time.perf_counter(), time.process_time()
    try:
        demo_command(scenario=scenario, out=out, loop="closed", quiet=True, **FIXED)
    finally:
        timers.restore()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    steps: dict[str, float] = {}
    for path in sorted((out / "mission").glob("iter-*/iteration.json")):
        for key, value in json.loads(path.read_text())["seconds"].items():
            if key != "iteration_s":
                steps[key] = steps.get(key, 0.0) + float(value)
    summary = json.loads((out / "mission" / "summary.json").read_text())
    return {
        "parts": timers.parts,
        "loop_steps_wall_s": steps,
        "iterations": summary["iterations"],
        "mission_s": summary["seconds"],
        "success": summary["judge"]["success"],
        "wall_s": wall,
        "cpu_s": cpu,
        "load": os.getloadavg(),
    }


def run_demo(scenario: str, out: Path) -> dict[str, Any]:
    """One one-shot demo run (``--loop open``): per stage {wall_s, cpu_s, workers_cpu_s}, and the totals."""
    from tadreamer.cli.demo import demo_command
    from tadreamer.pipeline.context import RunContext

    stages: dict[str, dict[str, float]] = {}
    original = RunContext.stage

    def timed(self: RunContext, name: str, *args: Any, **kwargs: Any) -> Any:
        w0, c0, d0 = time.perf_counter(), time.process_time(), descendants_cpu()
        try:
            return original(self, name, *args, **kwargs)
        finally:
            stages[name] = {
                "wall_s": time.perf_counter() - w0,
                "cpu_s": time.process_time() - c0,
                "workers_cpu_s": descendants_cpu() - d0,
            }

    RunContext.stage = timed  # type: ignore[method-assign]
    w0, c0, d0 = time.perf_counter(), time.process_time(), descendants_cpu()
    try:
        demo_command(scenario=scenario, out=out, loop="open", quiet=True, **FIXED)
    finally:
        RunContext.stage = original  # type: ignore[method-assign]
    return {
        "stages": stages,
        "wall_s": time.perf_counter() - w0,
        "cpu_s": time.process_time() - c0,
        "workers_cpu_s": descendants_cpu() - d0,
        "load": os.getloadavg(),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--loop", choices=("closed", "open"), default="closed")
    parser.add_argument("--scenario", default="red-box-2")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench-demo-") as tmp:
        for k in range(args.repeat):
            out = Path(tmp) / f"run-{k}"
            if args.loop == "closed":
                result = run_closed_demo(args.scenario, out)
                for name, s in sorted(result["parts"].items()):
                    print(f"  {name:38s} wall {s['wall_s']:6.2f} s  cpu {s['cpu_s']:6.2f} s  "
                          f"({s['calls']} calls)")  # fmt: skip
                for name, wall in result["loop_steps_wall_s"].items():
                    print(f"  loop step {name:28s} wall {wall:6.2f} s")
                load = ", ".join(f"{x:.1f}" for x in result["load"])
                print(f"run {k}: wall {result['wall_s']:.2f} s, cpu {result['cpu_s']:.2f} s, "
                      f"{result['iterations']} iterations (mission {result['mission_s']:.2f} s), "
                      f"success {result['success']}, load average {load}")  # fmt: skip
            else:
                result = run_demo(args.scenario, out)
                for name, s in result["stages"].items():
                    print(f"  {name:12s} wall {s['wall_s']:6.2f} s  cpu {s['cpu_s']:6.2f} s  "
                          f"workers {s['workers_cpu_s']:6.2f} s")  # fmt: skip
                load = ", ".join(f"{x:.1f}" for x in result["load"])
                print(f"run {k}: wall {result['wall_s']:.2f} s, cpu {result['cpu_s']:.2f} s + workers "
                      f"{result['workers_cpu_s']:.2f} s, load average {load}")  # fmt: skip
            runs.append(result)
    if args.json:
        record = {"scenario": args.scenario, "loop": args.loop, "runs": runs}
        args.json.write_text(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":  # the render workers re-import this module: only run from here
    sys.exit(main())
