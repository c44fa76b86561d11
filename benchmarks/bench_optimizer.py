"""Planner optimiser: plan and replan times on rough terrain, and the figures that say a plan is no worse.

Issue 20's timing target: "on shared/data/uneven_planner_terrain/desert.pcd a plan takes 4.2 s
today, 4.1 s of it in the optimiser". Here, on that map at default settings (the routes of
``bench_planner``'s terrain rows: both diagonals and 4 seeded ones):

- per route, a cold plan: total and optimiser seconds (best of ``--repeats``), samples,
  duration, length, max curvature, min clearance in the map, stops (pieces − 1);
- per route, a replan from the sample one third along the first plan to the same goal, cold
  and warm-started from the first plan (``plan(..., warm_start=)``): seconds (best of
  ``--repeats``) and the same figures.

Run with single-threaded BLAS, as the planner does. Prints one JSON object (with the machine,
its load and the start time); nothing is asserted::

    PYTHONPATH=src .venv/bin/python benchmarks/bench_optimizer.py [--repeats 3] [--out-json F]
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from tadreamer.experiments.bench_context import load_average, machine, started_utc
from tadreamer.experiments.terrain_reference import terrain_routes
from tadreamer.io import read_cloud
from tadreamer.planning import PlanningInfeasibleError, RobotConfig, build_map, plan
from tadreamer.types import Waypoints

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _figures(result: Any, seconds: float) -> dict[str, Any]:
    m = result.metrics
    return {
        "plan_s": round(seconds, 4),
        "optimize_s": round(result.timing["optimize_s"], 4),
        "samples": len(result.trajectory),
        "duration_s": round(float(result.trajectory.t[-1]), 3),
        "length_m": round(m.length_m, 3),
        "max_curvature": round(m.max_ground_curvature_inv_m, 3),
        "min_clearance_m": round(m.min_clearance_m, 3),
        "stops": len(result.pieces) - 1,
        "iterations": m.optimizer_iterations,
    }


def _best(repeats: int, fn: Any) -> tuple[Any, float]:
    best, result = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return result, best


def bench_desert(data: Path, repeats: int) -> list[dict[str, Any]]:
    cloud = read_cloud(data / "uneven_planner_terrain" / "desert.pcd", frame="world")
    robot = RobotConfig()
    m = build_map(cloud, robot)
    rows = []
    for k, (a, b) in enumerate(terrain_routes(cloud.points, 4, seed=len(cloud))):
        xy = np.array([a, b])
        z = m.terrain.height_at(xy)[0] + robot.ride_height
        wps = Waypoints.from_arrays("world", [0, 1], np.column_stack([xy, z]))
        try:
            first, s = _best(repeats, lambda w=wps: plan(m, w, robot))
        except PlanningInfeasibleError as exc:
            rows.append({"route": k, "infeasible": str(exc)})
            continue
        traj = first.trajectory
        mid = traj.position[len(traj) // 3]
        rest = Waypoints.from_arrays("world", [0, 1], np.vstack([mid, wps.positions[1]]))
        cold, cs = _best(repeats, lambda w=rest: plan(m, w, robot))
        row = {"route": k, "plan": _figures(first, s), "replan_cold": _figures(cold, cs)}
        if "warm_start" in inspect.signature(plan).parameters:  # (not before issue 20's warm start)
            warm, ws = _best(repeats, lambda w=rest, t=traj: plan(m, w, robot, warm_start=t))
            row["replan_warm"] = _figures(warm, ws)
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", type=Path, default=DATA, help="the shared sample data folder")
    ap.add_argument("--out-json", type=Path, default=None)
    args = ap.parse_args(argv)
    desert = args.data / "uneven_planner_terrain" / "desert.pcd"
    if not desert.is_file():
        print(f"ERROR: {desert} not found (give the shared data folder with --data)", file=sys.stderr)
        return 2
    out: dict[str, Any] = {"machine": machine(), "started": started_utc()}
    out["load_average_start"] = load_average()
    with threadpool_limits(1):
        out["desert"] = bench_desert(args.data, args.repeats)
    out["load_average_end"] = load_average()
    for key in ("plan", "replan_cold", "replan_warm"):
        times = [r[key]["plan_s"] for r in out["desert"] if key in r]
        out[f"median_{key}_s"] = float(np.median(times)) if times else None
    print(json.dumps({k: v for k, v in out.items() if k != "desert"}))
    if args.out_json:
        args.out_json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
