"""A small fixed workload whose results must not depend on the CPU or the load (issue 23).

Prints one JSON object: per workload, ``exact`` figures (counts, choices, file hashes: must be
identical everywhere) and ``approx`` figures (floats: may differ by rounding, relatively by far
less than 1e-6). Run by ``tools/check_determinism.py`` under each CPU variant; seeded, offline.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def video() -> dict[str, Any]:
    """A sim candidate rendered and encoded: the file the pipeline hashes."""
    from tadreamer.io.video import write_video
    from tadreamer.sim.camera import CameraConfig
    from tadreamer.sim.imagination import ImaginationConfig
    from tadreamer.sim.sidecar import CandidateSpec, simulate_from_spec

    clip = ImaginationConfig(camera=CameraConfig(48, 36, 80.0), fps=4.0)
    frames = simulate_from_spec(CandidateSpec("notice", seed=11, config=clip), render_video=True).frames
    with tempfile.TemporaryDirectory() as tmp:
        data = write_video(Path(tmp) / "v.mp4", frames, fps=4.0).read_bytes()
    return {
        "exact": {"frames_sha256": hashlib.sha256(frames.tobytes()).hexdigest()[:16],
                  "mp4_sha256": hashlib.sha256(data).hexdigest()[:16]},
        "approx": {},
    }  # fmt: skip


def plan_box() -> dict[str, Any]:
    """A ground mission through a box world (the planner's optimiser and timing)."""
    from tadreamer.planning import plan
    from tadreamer.sim.fixtures.box_worlds import box_world
    from tadreamer.types import Waypoints

    world = box_world(
        5, size=(12.0, 8.0), n_boxes=4, wall_x=None, keep_free=np.array([[1.5, 2.0], [10.0, 6.0]])
    )
    pos = np.array([[1.5, 2.0, 0.2], [10.0, 6.0, 0.2]])
    return _plan_figures(plan(world.cloud, Waypoints.from_arrays("world", [0, 1], pos)))


def shared_data() -> Path:
    """The shared sample data: ``$TADREAMER_SHARED_DATA``, else ``../shared/data`` beside the checkout."""
    return Path(
        os.environ.get("TADREAMER_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
    )


def plan_desert() -> dict[str, Any] | None:
    """A winding route over the uneven_planner desert at default settings, when the data is here:
    both optimisation rounds fail the hard checks and the guide is split at corners, so every
    decision of the optimiser (iteration limits, checks, split points) shows in the figures."""
    path = shared_data() / "uneven_planner_terrain" / "desert.pcd"
    if not path.is_file():
        return None
    from tadreamer.experiments.terrain_reference import terrain_routes
    from tadreamer.io import read_cloud
    from tadreamer.planning import RobotConfig, build_map, plan
    from tadreamer.types import Waypoints

    cloud = read_cloud(path, frame="world")
    robot = RobotConfig()
    m = build_map(cloud, robot)
    a, b = terrain_routes(cloud.points, 4, seed=len(cloud))[3]  # 4.2 s, 4 pieces before issue 20
    xy = np.array([a, b])
    z = m.terrain.height_at(xy)[0] + robot.ride_height
    return _plan_figures(plan(m, Waypoints.from_arrays("world", [0, 1], np.column_stack([xy, z])), robot))


def plan_utm() -> dict[str, Any] | None:
    """The shared ISPRS sample in UTM (the mission of test_planning_bounds), when the data is here."""
    folder = shared_data() / "pcl_isprs_terrain"
    if not folder.is_dir():
        return None
    from scipy.spatial import cKDTree

    from tadreamer.io import read_cloud
    from tadreamer.planning import plan
    from tadreamer.planning.config import airborne_lidar_robot
    from tadreamer.types import PointCloud, Waypoints

    full = read_cloud(folder / "samp61-utm.pcd", frame="world").points
    ref = read_cloud(folder / "samp61-utm-ground.pcd", frame="world").points
    robot = airborne_lidar_robot()
    origin = np.array([np.median(full[:, 0]), np.median(full[:, 1]), full[:, 2].min()])
    targets = origin[:2] + np.array([[-150.0, -150.0], [-50.0, -100.0], [50.0, -150.0]])
    ground = ref[cKDTree(ref[:, :2]).query(targets)[1]] + np.array([0.0, 0.0, robot.ride_height])
    wps = Waypoints.from_arrays("world", [0, 1, 2], ground)
    return _plan_figures(plan(PointCloud(full, frame="world"), wps, robot))


def _plan_figures(result: Any) -> dict[str, Any]:
    traj = result.trajectory
    return {
        "exact": {"samples": len(traj), "pieces": len(result.pieces),
                  "modes": "".join(m.value[0] for m in traj.modes)[:: max(1, len(traj) // 64)]},
        "approx": {"duration_s": float(traj.t[-1]), "length_m": float(result.metrics.length_m),
                   "end": [float(v) for v in traj.position[-1]],
                   "mid": [float(v) for v in traj.position[len(traj) // 2]]},
    }  # fmt: skip


def calibrate() -> dict[str, Any]:
    """Two-stage calibration of a synthetic case (trimmed ICP, global scale search)."""
    from tadreamer.calibration import calibrate as run
    from tadreamer.sim.fixtures.calibration_cases import make_case

    case = make_case(3)
    result = run(case.imagined, case.measured, case.image_hfov, camera_hfov=case.camera_hfov)
    return {
        "exact": {"iterations": int(result.iterations), "converged": bool(result.converged),
                  "warnings": sorted(str(w) for w in result.warnings)},
        "approx": {"scale": [float(v) for v in result.scale], "rmse": float(result.rmse)},
    }  # fmt: skip


WORKLOADS = {
    "video": video,
    "plan-box": plan_box,
    "plan-utm": plan_utm,
    "plan-desert": plan_desert,
    "calibrate": calibrate,
}


def main() -> int:
    out: dict[str, Any] = {}
    for name, fn in WORKLOADS.items():
        figures = fn()
        if figures is not None:
            out[name] = figures
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
