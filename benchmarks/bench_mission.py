"""Mission loop timing: one iteration (map update + re-calibration + replan), warm vs cold.

    .venv/bin/python benchmarks/bench_mission.py --runs KEEP_DIR [--out-json F]
    .venv/bin/python benchmarks/bench_mission.py --cpu-cells red-box-2:0,kfc:0 [--keep DIR] [--out-json F]

``KEEP_DIR`` holds the run folders of ``tadreamer bench mission --keep KEEP_DIR`` (closed-loop
cells). Figures, all measured here and printed (nothing is asserted):

- per iteration (every ``iter-K/iteration.json`` after the first, which is the cold start): the
  median and 95th percentile of ``iteration_s`` and of its parts (``map_update_s``,
  ``calibrate_s``, ``plan_s``);
- warm against cold re-calibration on the same data, in this run: for each run folder, the final
  map (``mission/map.ply``, into ``start``) and the scenario's imagined cloud (the sim imaginer
  from the cell's seed), a cold ``calibrate`` and a warm ``recalibrate`` from the first
  iteration's calibration, each timed;
- a first plan (the whole route from the start) against a replan (the second half of the route,
  from its middle) on the same final map, each timed. Replans are not warm-started (the planner
  has no warm start): this shows what a replan costs, not a warm-start speed-up.

``--cpu-cells SCENARIO:SEED,...`` runs those closed-loop cells here, one after the other, on the
process's CPU time (the loop's clock is ``time.process_time``; BLAS single-threaded), so that
the figures move less with what else runs on the machine than wall seconds do: per iteration
after the first its parts, and the planning maps built per iteration (``builds``). Run it once
per source tree (``PYTHONPATH=src``) to compare two versions on the same cells; ``--keep DIR``
keeps each cell's run folder, whose mission files can then be compared file by file.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    v = np.asarray(values)
    return {
        "n": len(v),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
    }


def iteration_figures(runs: list[Path]) -> dict[str, dict[str, float]]:
    parts: dict[str, list[float]] = {"iteration_s": [], "map_update_s": [], "calibrate_s": [], "plan_s": []}
    for run in runs:
        for f in sorted((run / "mission").glob("iter-*/iteration.json")):
            data = json.loads(f.read_text())
            if data["index"] == 0:
                continue
            for k in parts:
                parts[k].append(float(data["seconds"].get(k, 0.0)))
    return {k: _stats(v) for k, v in parts.items()}


def warm_cold(run: Path) -> dict[str, float]:
    from tadreamer.calibration import Calibration
    from tadreamer.errors import TadreamerError
    from tadreamer.experiments.mission_bench import robot_for
    from tadreamer.frames import Frame, invert_transform, transform_points
    from tadreamer.io.clouds import read_cloud
    from tadreamer.mission.recalibrate import recalibrate
    from tadreamer.planning import build_map, plan
    from tadreamer.reconstruct import fuse_reconstruction, reconstruction_waypoints
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.world import SimImaginer, SimWorld, dynamic_variant, split_variant
    from tadreamer.types import PointCloud, Waypoints

    summary = json.loads((run / "mission" / "summary.json").read_text())
    base, variant = split_variant(summary["scenario"])
    sc = dynamic_variant(variant)[0] if variant else get_scenario(base)
    start = SimWorld(sc, int(summary["seed"]))  # the mission's first imagination, from its start
    imagination = SimImaginer(sc, int(summary["seed"]), world=start).imagine(start.observe(), sc.instruction)
    recon = imagination.reconstruction
    fused = fuse_reconstruction(recon, stride=2)
    route_start = reconstruction_waypoints(recon, imagination.timeline)
    hfov = float(recon.intrinsics[0].hfov)
    T_world_start = sc.T_world_start
    world_map = read_cloud(run / "mission" / "map.ply")
    measured = transform_points(invert_transform(T_world_start), world_map.points)
    first = Calibration.from_dict(
        json.loads((run / "mission" / "iter-0" / "calibration.json").read_text())["calibration"]
    )
    t0 = time.perf_counter()
    cold = recalibrate(fused.points, measured, hfov, camera_hfov=imagination.camera_hfov)
    cold_s = time.perf_counter() - t0
    half = len(route_start) // 2
    focus = first.apply_points(route_start.positions)[half:]
    t0 = time.perf_counter()
    warm = recalibrate(
        fused.points, measured, hfov, camera_hfov=imagination.camera_hfov, previous=first, focus=focus
    )
    warm_s = time.perf_counter() - t0
    robot = robot_for(sc)
    route = cold.calibration.apply_waypoints(route_start).transformed(T_world_start, Frame.WORLD)
    imagined = PointCloud(
        transform_points(T_world_start, cold.calibration.apply_points(fused.points)), {}, Frame.WORLD
    )
    cloud = PointCloud(
        world_map.points,
        {"viewpoint": np.asarray(world_map.attributes["viewpoint"]).astype(np.int64)},
        Frame.WORLD,
    )
    vps = np.asarray(json.loads((run / "mission" / "map.json").read_text())["viewpoints"], dtype=np.float64)
    out = {
        "scenario": summary["scenario"],
        "seed": summary["seed"],
        "cold_calibration_s": cold_s,
        "warm_calibration_s": warm_s,
        "warm_how": warm.how,
    }
    for name, wps in (("first_plan_s", route), ("replan_s", Waypoints(route.frame, route.items[half:]))):
        t0 = time.perf_counter()
        try:
            m = build_map(cloud, robot, include=wps.positions, viewpoints=vps, start=None, imagined=imagined)
            plan(m, wps, robot)
            out[name] = time.perf_counter() - t0
        except TadreamerError as exc:  # a figure, not a check: say why it is missing
            out[name] = math.nan
            out[name.replace("_s", "_error")] = str(exc)[:200]
    return out


def cpu_cells(cells: list[tuple[str, int]], keep: Path | None) -> dict[str, object]:
    """The ``cells`` run closed-loop here on CPU time (see the module docstring)."""
    import os

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from threadpoolctl import threadpool_limits

    import tadreamer.planning.mapping as mapping
    from tadreamer.experiments.mission_bench import simulated_mission
    from tadreamer.mission import MissionConfig

    builds = [0]
    build = mapping.build_selected if hasattr(mapping, "build_selected") else mapping.build_map
    name = build.__name__

    def counted(*a: object, **k: object) -> object:
        builds[0] += 1
        return build(*a, **k)

    setattr(mapping, name, counted)
    for mod in ("tadreamer.mission.loop", "tadreamer.mission.floor", "tadreamer.mission.maps"):
        module = __import__(mod, fromlist=["x"])
        if getattr(module, name, None) is build:
            setattr(module, name, counted)
    wall = time.perf_counter
    time.perf_counter = time.process_time  # the loop's clock on this process's CPU time
    rows: list[dict[str, object]] = []
    per_cell = []
    try:
        for scenario, seed in cells:
            first = len(rows)

            def record(it: Any, cell: str = f"{scenario}-{seed}") -> None:
                rows.append({"cell": cell, "index": it.index, **it.seconds, "builds": builds[0]})
                builds[0] = 0

            builds[0] = 0
            t0 = time.process_time()
            run = None if keep is None else keep / f"{scenario}-seed{seed}-closed"
            with threadpool_limits(1):
                _, checks, err = simulated_mission(
                    scenario, seed, MissionConfig.from_dict({"loop": "closed"}), run, on_iteration=record
                )
            per_cell.append(
                {
                    "cell": f"{scenario}-{seed}",
                    "success": all(checks.values()),
                    "goal_error_m": err,
                    "iterations": len(rows) - first,
                    "cpu_s": time.process_time() - t0,
                }
            )
    finally:
        time.perf_counter = wall
    later = [r for r in rows if r["index"] != 0]
    keys = ("iteration_s", "map_update_s", "calibrate_s", "plan_s", "builds")
    return {
        "cells": per_cell,
        "iterations": {k: _stats([float(r.get(k, 0.0)) for r in later]) for k in keys},  # type: ignore[arg-type]
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, help="folder of kept closed-loop cells")
    ap.add_argument("--cpu-cells", help="SCENARIO:SEED,... to run closed-loop here on CPU time")
    ap.add_argument("--keep", type=Path, help="with --cpu-cells: keep each cell's run folder here")
    ap.add_argument("--warm-cold", type=int, default=2, help="how many run folders to time warm vs cold on")
    ap.add_argument("--out-json", type=Path)
    args = ap.parse_args()
    if args.cpu_cells:
        try:
            cells = [(c.rsplit(":", 1)[0], int(c.rsplit(":", 1)[1])) for c in args.cpu_cells.split(",")]
        except (IndexError, ValueError):
            ap.error(f"--cpu-cells: expected SCENARIO:SEED,..., got {args.cpu_cells!r}")
        result = {"machine": platform.processor() or platform.machine(), **cpu_cells(cells, args.keep)}
        print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=2))
        if args.out_json:
            args.out_json.write_text(json.dumps(result, indent=2) + "\n")
        return
    if args.runs is None:
        ap.error("give --runs KEEP_DIR or --cpu-cells")
    runs = sorted(
        p
        for p in args.runs.iterdir()
        if p.name.endswith("-closed") and (p / "mission" / "summary.json").is_file()
    )
    result = {
        "machine": platform.processor() or platform.machine(),
        "runs": [p.name for p in runs],
        "iterations": iteration_figures(runs),
        "warm_cold": [warm_cold(r) for r in runs[: args.warm_cold]],
    }
    print(json.dumps(result, indent=2))
    if args.out_json:
        args.out_json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
