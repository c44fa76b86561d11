from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from tadreamer.cli import app
from tadreamer.io import write_cloud, write_waypoints
from tadreamer.types import Waypoints

runner = CliRunner()


def _files(tmp_path, wall_world, modes, frame="world"):
    write_cloud(tmp_path / "map.ply", wall_world.cloud)
    pos = np.array([[1.5, 2.0, 0.0], [3.5, 3.0, 0.0], [6.0, 4.0, 2.6], [8.5, 5.0, 0.0]])[: len(modes)]
    write_waypoints(
        tmp_path / "wps.json", Waypoints.from_arrays(frame, np.arange(len(modes)), pos, modes=modes)
    )
    return ["--map", str(tmp_path / "map.ply"), "--waypoints", str(tmp_path / "wps.json")]


def test_plan_writes_json_csv_and_bag(tmp_path, wall_world):
    args = _files(tmp_path, wall_world, ["ground", "ground", "air", "ground"])
    (tmp_path / "robot.toml").write_text("radius = 0.3\n[air]\nmax_speed = 1.5\n")
    out = tmp_path / "traj.json"
    res = runner.invoke(
        app,
        [
            "plan",
            *args,
            "--robot",
            str(tmp_path / "robot.toml"),
            "--out",
            str(out),
            "--csv",
            str(tmp_path / "t.csv"),
            "--path-bag",
            str(tmp_path / "p.bag"),
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["robot"]["air"]["max_speed"] == 1.5
    assert {s["event"] for s in doc["samples"]} == {None, "takeoff", "land"}
    assert (tmp_path / "t.csv").stat().st_size > 0 and (tmp_path / "p.bag").exists()


def test_infeasible_plan_fails_without_output(tmp_path, wall_world):
    args = _files(tmp_path, wall_world, ["ground", "ground", "ground", "ground"])
    out = tmp_path / "traj.json"
    res = runner.invoke(app, ["plan", *args, "--out", str(out)])
    assert res.exit_code == 1
    assert "segment 0 (ground, waypoints 0→3) is blocked" in res.output
    assert "Traceback" not in res.output and not out.exists()


def test_start_frame_waypoints_are_refused(tmp_path, wall_world):
    args = _files(tmp_path, wall_world, ["ground", "ground"], frame="start")
    res = runner.invoke(app, ["plan", *args, "--out", str(tmp_path / "o.json")])
    assert res.exit_code == 1 and "planner needs 'world'" in res.output


def test_an_existing_bag_is_refused_before_planning_and_nothing_is_written(tmp_path, wall_world):
    args = _files(tmp_path, wall_world, ["ground", "ground", "air", "ground"])
    (tmp_path / "mine.bag").write_text("x")
    out = tmp_path / "traj.json"
    res = runner.invoke(app, ["plan", *args, "--out", str(out), "--path-bag", str(tmp_path / "mine.bag")])
    assert res.exit_code == 1 and "--path-bag" in res.output and "exists; pass --force" in res.output
    assert "Traceback" not in res.output
    assert not out.exists() and (tmp_path / "mine.bag").read_text() == "x"


def test_plan_outputs_read_back_with_the_io_readers(tmp_path, wall_world):
    from tadreamer.io.trajectory import read_trajectory, read_trajectory_csv

    args = _files(tmp_path, wall_world, ["ground", "ground", "air", "ground"])
    out, csv_path = tmp_path / "traj.json", tmp_path / "t.csv"
    res = runner.invoke(app, ["plan", *args, "--out", str(out), "--csv", str(csv_path)])
    assert res.exit_code == 0, res.output
    doc = read_trajectory(out)
    rows = read_trajectory_csv(csv_path)
    assert np.allclose(rows.position, doc.trajectory.position, atol=5e-7)
    assert rows.modes == doc.trajectory.modes and rows.events == doc.trajectory.events
    assert doc.metrics["takeoffs"] == 1 and set(doc.metrics["planning_time_s"]) >= {"plan_s", "map_s"}


def test_the_map_frame_is_checked(tmp_path, wall_world):
    from tadreamer.types import PointCloud

    args = _files(tmp_path, wall_world, ["ground", "ground"])
    wps = args[args.index("--waypoints") + 1]
    write_cloud(tmp_path / "map.pcd", wall_world.cloud)  # PCD: no frame tag
    base = ["plan", "--waypoints", wps, "--out", str(tmp_path / "o.json")]
    res = runner.invoke(app, [*base, "--map", str(tmp_path / "map.pcd")])
    assert res.exit_code == 1 and "carry no frame tag" in res.output and "--map-frame world" in res.output
    res = runner.invoke(app, [*base, "--map", str(tmp_path / "map.pcd"), "--map-frame", "world"])
    assert res.exit_code == 0, res.output
    write_cloud(tmp_path / "start.ply", PointCloud(wall_world.cloud.points, frame="start"))
    res = runner.invoke(app, [*base, "--map", str(tmp_path / "start.ply"), "--out", str(tmp_path / "p.json")])
    assert res.exit_code == 1 and "'start'" in res.output and "tadreamer frames apply" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "p.json").exists()


def test_waypoints_without_a_mode_are_an_error_naming_the_file_and_the_waypoint(tmp_path, wall_world):
    args = _files(tmp_path, wall_world, ["ground", "ground"])
    doc = json.loads((tmp_path / "wps.json").read_text())
    del doc["waypoints"][1]["mode"]
    (tmp_path / "wps.json").write_text(json.dumps(doc))
    res = runner.invoke(app, ["plan", *args, "--out", str(tmp_path / "o.json")])
    assert res.exit_code == 1 and "wps.json" in res.output and "waypoint 1 lacks mode" in res.output


def test_repair_modes_and_viewpoints_from_the_command_line(tmp_path, wall_world):
    args = _files(tmp_path, wall_world, ["ground", "ground"])
    pos = np.array([[1.5, 2.0, 0.2], [3.5, 3.0, 0.2], [8.5, 5.0, 0.2], [10.5, 6.0, 0.2]])
    write_waypoints(
        tmp_path / "wps.json", Waypoints.from_arrays("world", np.arange(4), pos, modes=["ground"] * 4)
    )
    out = tmp_path / "traj.json"
    res = runner.invoke(app, ["plan", *args, "--out", str(out)])  # repair: the default, as in the pipeline
    assert res.exit_code == 0, res.output
    assert "1 mode repair(s)" in res.output and "warning: mode repair" in res.output
    doc = json.loads(out.read_text())
    assert doc["modes"] == "repair" and doc["repairs"][0]["to"] == "air"
    bad = runner.invoke(app, ["plan", *args, "--out", str(tmp_path / "b.json"), "--viewpoint", "1,2"])
    assert bad.exit_code == 1 and "--viewpoint: expected three finite numbers" in bad.output
    bad = runner.invoke(app, ["plan", *args, "--out", str(tmp_path / "b.json"), "--mode-policy", "lenient"])
    assert bad.exit_code == 1 and "--mode-policy must be 'strict' or 'repair'" in bad.output
    strict = runner.invoke(app, ["plan", *args, "--out", str(tmp_path / "s.json"), "--mode-policy", "strict"])
    assert strict.exit_code == 1 and not (tmp_path / "s.json").exists()  # the blocked ground leg


def test_the_notice_start_frame_from_the_command_line(tmp_path):
    # the reproduction: the start ToF frame in 'world' and the scenario's route
    from tadreamer.experiments.planner_missions import start_frame_cloud
    from tadreamer.sim.scenarios import get_scenario

    scenario = get_scenario("notice")
    cloud, origin = start_frame_cloud(scenario)
    write_cloud(tmp_path / "measured_world.ply", cloud)
    write_waypoints(tmp_path / "route.json", scenario.route)
    (tmp_path / "robot.toml").write_text("radius = 0.2\nride_height = 0.25\nbody_height = 0.4\n")
    base = [
        "plan",
        "--map",
        str(tmp_path / "measured_world.ply"),
        "--waypoints",
        str(tmp_path / "route.json"),
    ]
    base += ["--robot", str(tmp_path / "robot.toml"), "--out", str(tmp_path / "t.json")]
    res = runner.invoke(app, base)
    assert res.exit_code == 1 and "below the map's ground" in res.output and "ceiling" in res.output
    res = runner.invoke(app, [*base, "--viewpoint", ",".join(f"{v:.6f}" for v in origin)])
    assert res.exit_code == 1 and "no measured ground" in res.output
    assert not (tmp_path / "t.json").exists()


def test_plan_on_imagined_ground_from_the_command_line(tmp_path):
    from tadreamer.sim.fixtures.box_worlds import boxes_world
    from tadreamer.types import PointCloud

    world = boxes_world([], (12.0, 6.0))
    pts = world.cloud.points
    write_cloud(tmp_path / "measured.ply", PointCloud(pts[pts[:, 0] < 6.0], frame="world"))
    write_cloud(tmp_path / "imagined.ply", PointCloud(pts + np.array([0.0, 0.0, 0.03]), frame="world"))
    write_waypoints(
        tmp_path / "wps.json",
        Waypoints.from_arrays("world", [0, 1], [[2.0, 3.0, 0.2], [10.0, 3.0, 0.23]], modes=["ground"] * 2),
    )
    base = ["plan", "--map", str(tmp_path / "measured.ply"), "--waypoints", str(tmp_path / "wps.json")]
    out = tmp_path / "t.json"
    res = runner.invoke(app, [*base, "--out", str(out)])
    assert res.exit_code == 1 and "no measured ground" in res.output
    res = runner.invoke(app, [*base, "--out", str(out), "--imagined", str(tmp_path / "imagined.ply")])
    assert res.exit_code == 0, res.output
    samples = json.loads(out.read_text())["samples"]
    assert not samples[0]["imagined"] and samples[-1]["imagined"]
    assert "rest on imagined geometry only" in res.output
