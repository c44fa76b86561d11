"""Calibration benchmark: accuracy on seeded synthetic cases, speed against Open3D, peak memory.

    .venv/bin/python benchmarks/bench_calibration.py              # everything (about 10 min on 2 cores)
    .venv/bin/python benchmarks/bench_calibration.py --cases 10 --skip-speed --skip-memory

Accuracy: ``--cases`` seeded cases from :func:`tadreamer.sim.fixtures.calibration_cases.make_case` (per-axis
scales in 0.6–1.8, rotation up to 10°, translation up to 0.5 m, 1 % depth noise, 20 % outliers,
the sensor seeing 30–90 % of the imagined cloud), every method on the same cases; with the share
of waypoints whose true error lies within their stated bound (``uncertainty_m``, issue 21).
Speed: ``ours`` on 200k imagined / 100k measured points against Open3D's
point-to-point ICP with scaling (30 iterations) on the same clouds, in the same run (Open3D is
the optional ``bench`` extra; skipped with a message when missing). Memory: peak traced
allocation and peak RSS of ``ours`` on 2M imagined points, in a fresh subprocess.
All figures are measured here and printed; nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import resource
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

from tadreamer.calibration import CalibrationOptions, UncertaintyOptions, calibrate, list_methods
from tadreamer.scaled_transform import rotation_angle
from tadreamer.sim.fixtures.calibration_cases import make_case
from tadreamer.types import PointCloud

TARGETS = {"scale_percent": 2.0, "rotation_deg": 0.5, "translation_cm": 3.0}


#: The synthetic cases' imagined route is the true one distorted exactly like the cloud, so the
#: stated bounds are measured on the map's uncertainty alone (no route drift to state).
EXACT_ROUTE = CalibrationOptions(uncertainty=UncertaintyOptions(route_drift=0.0))


def accuracy(cases: int, size: int, methods: list[str]) -> dict[str, dict[str, float]]:
    """Per method: medians and 90th percentiles of the errors over ``cases`` seeded cases, and how
    the stated waypoint bounds (``uncertainty_m``) hold."""
    rows: dict[str, list[tuple[float, ...]]] = {m: [] for m in methods}
    bounds: dict[str, list[tuple[float, float]]] = {m: [] for m in methods}
    overlaps = []
    for seed in range(cases):
        case = make_case(seed, n_imagined=size, n_measured=size // 2)
        overlaps.append(case.overlap)
        for method in methods:
            cal = calibrate(case.imagined, case.measured, case.image_hfov, method=method, options=EXACT_ROUTE)
            calibrated = cal.apply_waypoints(case.waypoints)
            off = np.linalg.norm(calibrated.positions - case.true_waypoints.positions, axis=1)[1:]
            bounds[method] += list(zip(off, calibrated.uncertainties[1:], strict=True))
            scale_err = np.abs(cal.scale / case.truth.scale - 1.0) * 100.0
            rot = math.degrees(rotation_angle(cal.rotation @ case.truth.rotation.T))
            trans = float(np.linalg.norm(cal.translation - case.truth.translation)) * 100.0
            rows[method].append(
                (*scale_err, rot, trans, cal.timing["total_s"], len(cal.warnings), cal.must_not_use)
            )
        print(f"  case {seed:2d}: overlap {case.overlap:.2f}", end="\r", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    summary = {}
    for method, values in rows.items():
        a = np.array(values)
        per_axis = a[:, :3].reshape(-1)
        ok = (a[:, :3].max(axis=1) <= TARGETS["scale_percent"]) & (a[:, 3] <= TARGETS["rotation_deg"])
        ok &= a[:, 4] <= TARGETS["translation_cm"]
        summary[method] = {
            "scale_err_median_percent": float(np.median(per_axis)),
            "scale_err_p90_percent": float(np.percentile(per_axis, 90)),
            "rotation_err_median_deg": float(np.median(a[:, 3])),
            "translation_err_median_cm": float(np.median(a[:, 4])),
            "cases_meeting_all_targets": float(ok.mean()),
            "time_median_s": float(np.median(a[:, 5])),
            "cases_with_warnings": float(np.mean(a[:, 6] > 0)),
            "cases_must_not_use": float(np.mean(a[:, 7] > 0)),
            "cases_over_5_percent_scale_error_unflagged": float(
                np.mean((a[:, :3].max(axis=1) > 5.0) & (a[:, 7] == 0))
            ),
            **_coverage(np.array(bounds[method])),
        }
    summary["_cases"] = {
        "count": cases,
        "size": size,
        "overlap_min": min(overlaps),
        "overlap_max": max(overlaps),
    }
    return summary


def _coverage(pairs: np.ndarray) -> dict[str, float]:
    """(error, bound) per waypoint → the share within its bound and the median bound and error."""
    if not len(pairs) or not np.isfinite(pairs[:, 1]).any():
        return {}
    err, bound = pairs[:, 0], pairs[:, 1]
    return {
        "waypoints_within_bound": float(np.mean(err <= bound)),
        "waypoint_bound_median_m": float(np.median(bound)),
        "waypoint_error_median_m": float(np.median(err)),
    }


def speed(repeats: int, seeds: tuple[int, ...] = (4, 5, 6)) -> dict[str, object]:
    """Wall time of ``ours`` vs Open3D point-to-point ICP with scaling (30 iterations), same clouds.

    Open3D's time depends on how many points lie within its correspondence distance, so the
    comparison runs on several cases; each case's ratio is taken in the same run.
    """
    try:
        import open3d as o3d
    except ImportError:
        o3d = None
    per_case = []
    for seed in seeds:
        case = make_case(seed, n_imagined=200_000, n_measured=100_000)
        ours = []
        for _ in range(repeats):
            start = time.perf_counter()
            cal = calibrate(case.imagined, case.measured, case.image_hfov)
            ours.append(time.perf_counter() - start)
        row: dict[str, object] = {
            "seed": seed,
            "imagined_points": len(case.imagined),
            "measured_points": len(case.measured),
            "ours_s": float(np.median(ours)),
            "ours_scale_err_max_percent": float(np.max(np.abs(cal.scale / case.truth.scale - 1)) * 100),
        }
        if o3d is not None:
            row.update(_open3d_time(o3d, case, repeats))
            row["ratio_ours_to_open3d"] = row["ours_s"] / row["open3d_s"]
        per_case.append(row)
    result: dict[str, object] = {"cases": per_case}
    if o3d is None:
        result["open3d"] = "skipped: open3d is not installed (pip install 'tadreamer[bench]')"
    else:
        result["open3d_version"] = o3d.__version__
        result["open3d_max_correspondence_distance_m"] = 1.0
        result["ratio_median"] = float(np.median([r["ratio_ours_to_open3d"] for r in per_case]))
    return result


def _open3d_time(o3d, case, repeats: int) -> dict[str, float]:
    reg = o3d.pipelines.registration
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(case.imagined.points)))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(case.measured.points)))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fit = reg.registration_icp(
            source,
            target,
            1.0,
            np.eye(4),
            reg.TransformationEstimationPointToPoint(with_scaling=True),
            reg.ICPConvergenceCriteria(relative_fitness=0.0, relative_rmse=0.0, max_iteration=30),
        )
        times.append(time.perf_counter() - start)
    T = np.asarray(fit.transformation)
    return {"open3d_s": float(np.median(times)), "open3d_scale": float(np.cbrt(np.linalg.det(T[:3, :3])))}


def memory_child() -> dict[str, float]:
    """Runs in a fresh process: ``ours`` on 2M imagined points (a 200k case tiled with 1 mm jitter)."""
    case = make_case(4, n_imagined=200_000, n_measured=100_000)
    rng = np.random.default_rng(0)
    big = np.concatenate(
        [case.imagined.points + rng.normal(0, 1e-3, case.imagined.points.shape) for _ in range(10)]
    )
    imagined = PointCloud(big)
    del big
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    tracemalloc.start()
    start = time.perf_counter()
    cal = calibrate(imagined, case.measured, case.image_hfov)
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        "imagined_points": len(imagined),
        "measured_points": len(case.measured),
        "traced_peak_mb": peak / 2**20,
        "process_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rss_before_calibrate_mb": rss_before,
        "seconds": seconds,
        "scale_err_max_percent": float(np.max(np.abs(cal.scale / case.truth.scale - 1)) * 100),
    }


def memory() -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, __file__, "--memory-child"], check=True, capture_output=True, text=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def _print_accuracy(summary: dict[str, dict[str, float]]) -> None:
    meta = summary["_cases"]
    print(
        f"\nAccuracy: {meta['count']} cases, {meta['size']} imagined / {meta['size'] // 2} measured points, "
        f"sensor sees {meta['overlap_min']:.2f}–{meta['overlap_max']:.2f} of the imagined cloud\n"
    )
    print("| method | per-axis scale err median (p90) % | rotation median ° | translation median cm | "
          "cases meeting all targets | cases with warnings | must not use | > 5 % unflagged | "
          "time median s | waypoints within bound | median bound / error mm |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for method, s in summary.items():
        if method.startswith("_"):
            continue
        print(
            f"| {method} | {s['scale_err_median_percent']:.2f} ({s['scale_err_p90_percent']:.1f}) | "
            f"{s['rotation_err_median_deg']:.3f} | {s['translation_err_median_cm']:.2f} | "
            f"{100 * s['cases_meeting_all_targets']:.0f}% | {100 * s['cases_with_warnings']:.0f}% | "
            f"{100 * s['cases_must_not_use']:.0f}% | "
            f"{100 * s['cases_over_5_percent_scale_error_unflagged']:.0f}% | "
            f"{s['time_median_s']:.2f} | {100 * s.get('waypoints_within_bound', math.nan):.0f}% | "
            f"{1000 * s.get('waypoint_bound_median_m', math.nan):.0f} / "
            f"{1000 * s.get('waypoint_error_median_m', math.nan):.0f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--cases", type=int, default=50)
    parser.add_argument("--size", type=int, default=20000, help="imagined points per accuracy case")
    parser.add_argument("--methods", default=",".join(list_methods()))
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--skip-accuracy", action="store_true")
    parser.add_argument("--skip-speed", action="store_true")
    parser.add_argument("--skip-memory", action="store_true")
    parser.add_argument("--json", type=Path, help="also write all figures to this JSON file")
    parser.add_argument("--memory-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        print(json.dumps(memory_child()))
        return
    cpu = next(
        (line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
         if line.startswith("model name")),
        platform.processor(),
    )  # fmt: skip
    report: dict[str, object] = {
        "date": time.strftime("%Y-%m-%d"),
        "cpu": cpu,
        "python": platform.python_version(),
    }
    print(f"{report['date']} · {cpu} · Python {report['python']}")
    if not args.skip_accuracy:
        report["accuracy"] = acc = accuracy(args.cases, args.size, args.methods.split(","))
        _print_accuracy(acc)
    if not args.skip_speed:
        report["speed"] = sp = speed(args.repeats)
        print("\nSpeed:", json.dumps(sp, indent=2))
    if not args.skip_memory:
        report["memory"] = mem = memory()
        print("\nMemory:", json.dumps(mem, indent=2))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
