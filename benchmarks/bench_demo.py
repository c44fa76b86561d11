"""`tadreamer demo`'s time (target, issue 22: <= 15 s wall on 2 cores): wall and CPU per stage.

Runs ``tadreamer demo`` in this process (a fresh run folder each repetition) and prints, per
stage, the wall time and the CPU time of this process (all its threads) and of the sim render
workers (the live processes below this one: the forkserver and its workers, read from /proc, so
Linux only), then the totals and the load average. ``TADREAMER_SIM_WORKERS=1`` renders in
threads of this process instead (the way before issue 22's worker processes).

    python benchmarks/bench_demo.py [--scenario red-box-2] [--repeat 2] [--json out.json]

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


def run_demo(scenario: str, out: Path) -> dict[str, Any]:
    """One demo run: per stage {wall_s, cpu_s, workers_cpu_s}, and the totals."""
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
        demo_command(scenario=scenario, out=out, seed=0, rerun=False, quiet=True, show_config=False)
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
    parser.add_argument("--scenario", default="red-box-2")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench-demo-") as tmp:
        for k in range(args.repeat):
            result = run_demo(args.scenario, Path(tmp) / f"run-{k}")
            runs.append(result)
            for name, s in result["stages"].items():
                print(f"  {name:12s} wall {s['wall_s']:6.2f} s  cpu {s['cpu_s']:6.2f} s  "
                      f"workers {s['workers_cpu_s']:6.2f} s")  # fmt: skip
            load = ", ".join(f"{x:.1f}" for x in result["load"])
            print(f"run {k}: wall {result['wall_s']:.2f} s, cpu {result['cpu_s']:.2f} s + workers "
                  f"{result['workers_cpu_s']:.2f} s, load average {load}")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps({"scenario": args.scenario, "runs": runs}, indent=2))
    return 0


if __name__ == "__main__":  # the render workers re-import this module: only run from here
    sys.exit(main())
