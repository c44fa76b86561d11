"""`tadreamer sim` and `tadreamer bench calibration` through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from tadreamer.cli import app
from tadreamer.frames import Frame
from tadreamer.io import read_cloud, read_json, read_waypoints

runner = CliRunner()


def test_sim_list_shows_all_scenarios():
    result = runner.invoke(app, ["sim", "list"])
    assert result.exit_code == 0, result.output
    for name in ("slope", "grassland", "kfc", "notice", "red-box-1", "red-box-2", "square"):
        assert name in result.output


@pytest.mark.slow
def test_sim_render_writes_observation_and_ground_truth(tmp_path):
    out = tmp_path / "obs"
    result = runner.invoke(
        app, ["sim", "render", "red-box-2", "--out", str(out), "--frame-count", "2", "--seed", "3"]
    )
    assert result.exit_code == 0, result.output
    frames = read_json(out / "frames.json")
    assert frames["source"] == "sim" and [f["file"] for f in frames["frames"]] == [
        "frames/000000.png",
        "frames/000001.png",
    ]
    assert Image.open(out / "frames" / "000000.png").size == (320, 240)
    cloud = read_cloud(out / "measured.ply")  # the ToF's own frame, as a sensor records it
    assert cloud.frame is Frame.SENSOR and {"label", "confidence"} <= set(cloud.attributes)
    assert read_cloud(out / "measured_start.ply").frame is Frame.START
    assert read_json(out / "observation.json")["extrinsics"]["source"] == "given"
    depth = np.load(out / "tof_depth.npy")
    png = np.asarray(Image.open(out / "tof_depth.png"))
    np.testing.assert_allclose(png / 1000.0, depth, atol=6e-4)
    assert (depth > 0).sum() == len(cloud)
    truth = read_json(out / "scenario.json")
    assert truth["source"] == "sim" and truth["expected_modes"] == ["ground", "air", "ground"]
    assert read_waypoints(out / "route_world.json").frame is Frame.WORLD
    assert read_waypoints(out / "route_start.json").frame is Frame.START
    assert (out / "instruction.txt").read_text().startswith("Go to the red box")
    assert read_json(out / "camera.json")["width"] == 320
    assert len(read_json(out / "odometry.json")["samples"]) == 2
    for path in sorted(out.glob("*.json")):  # every JSON file the simulator wrote is labelled
        data = read_json(path)
        assert data.get("source") == "sim", path.name


def test_sim_render_refuses_bad_input_with_one_line(tmp_path):
    out = tmp_path / "obs"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = runner.invoke(app, ["sim", "render", "kfc", "--out", str(out)])
    assert result.exit_code == 1
    assert "exists and is not empty; pass --force" in result.output and "Traceback" not in result.output
    assert (out / "keep.txt").read_text() == "mine"
    result = runner.invoke(app, ["sim", "render", "atlantis", "--out", str(tmp_path / "x")])
    assert result.exit_code == 1 and "unknown scenario 'atlantis'" in result.output
    assert not (tmp_path / "x").exists()
    result = runner.invoke(
        app, ["sim", "render", "kfc", "--out", str(tmp_path / "y"), "--failure", "zoom-only"]
    )
    assert result.exit_code == 1 and "--failure needs --imagine" in result.output


@pytest.mark.slow
def test_bench_calibration_cli_writes_json_and_markdown(tmp_path):
    pytest.importorskip("tadreamer.calibration")
    out_json, out_md = tmp_path / "t2.json", tmp_path / "t2.md"
    result = runner.invoke(
        app,
        ["bench", "calibration", "--scenarios", "red-box-1", "--methods", "raw,ours", "--width", "96",
         "--height", "72", "--out-json", str(out_json), "--out-md", str(out_md)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "ours vs raw: mean MADE reduced by" in result.output
    data = json.loads(out_json.read_text())
    assert [c["method"] for c in data["cells"]] == ["raw", "ours"] and data["source"] == "sim"
    assert "| red-box-1 |" in out_md.read_text()
    # issue 21's contract: the route oracle beside the linear one, a bound per cell, the tied default
    assert data["route_oracle_waypoint_mean_m"] > 0 and data["linear_oracle_waypoint_mean_m"] > 0
    assert data["config"]["distortion"]["ranges"]["route"] == "tied"
    for cell in data["cells"]:
        assert cell["waypoint_bound_m"] == pytest.approx(max(cell["waypoint_bounds_m"]))
        assert len(cell["waypoint_bounds_m"]) == len(cell["waypoint_errors_m"]) > 0
    bad = runner.invoke(app, ["bench", "calibration", "--methods", "raw,magic"])
    assert bad.exit_code == 1 and "unknown methods ['magic']" in bad.output
