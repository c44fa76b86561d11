"""`tadreamer calibrate` on files: the JSON contract, waypoints in the output, and bad inputs."""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from tadreamer.calibration import CalibrationOptions, SearchOptions
from tadreamer.cli import app
from tadreamer.io import read_waypoints, write_cloud, write_waypoints
from tadreamer.io.calibration import read_calibration
from tadreamer.io.waypoints import waypoints_from_dict
from tadreamer.scaled_transform import ScaledTransform
from tadreamer.sim.fixtures.calibration_cases import make_case
from tadreamer.types import PointCloud, Waypoints

runner = CliRunner()
KEYS = {"method", "scale", "rotation", "translation", "stage1", "rmse", "overlap", "iterations",
        "converged", "warnings", "timing", "waypoints", "options", "seed", "uncertainty"}  # fmt: skip


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("calib")
    case = make_case(4, n_imagined=6000, n_measured=3000, truth=ScaledTransform.from_scale([1.3, 0.9, 1.2]))
    write_cloud(d / "imagined.ply", case.imagined)
    write_cloud(d / "measured.pcd", case.measured)
    write_waypoints(d / "waypoints.json", case.waypoints)
    return d, case


def _run(*args):
    return runner.invoke(app, ["calibrate", *map(str, args)])


@pytest.mark.slow
def test_calibrate_writes_the_contract(files):
    d, case = files
    out = d / "out" / "calibration.json"
    hfov = math.degrees(case.image_hfov)
    r = _run("--imagined", d / "imagined.ply", "--measured", d / "measured.pcd", "--hfov", hfov,
             "--camera-hfov", math.degrees(case.camera_hfov), "--waypoints", d / "waypoints.json",
             "--out", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    assert set(data) >= KEYS and data["method"] == "ours"
    assert np.array(data["rotation"]).shape == (3, 3) and len(data["scale"]) == len(data["translation"]) == 3
    assert data["stage1"]["kappa_source"] == "camera-hfov"
    assert set(data["timing"]) >= {"stage1_s", "stage2_s", "total_s"}
    assert np.allclose(data["scale"], [1.3, 0.9, 1.2], rtol=0.05)
    wps = waypoints_from_dict(data["waypoints"])  # same format as the input file
    source = read_waypoints(d / "waypoints.json")
    assert wps.frame.value == "start" and wps.modes == source.modes and len(wps) == len(source)
    q = (source.positions * data["scale"]) @ np.array(data["rotation"]).T + data["translation"]
    assert np.allclose(wps.positions, q)
    # issue 21: every calibrated waypoint states its 95 % bound, the record it comes from is kept
    bounds = [w["uncertainty_m"] for w in data["waypoints"]["waypoints"]]
    assert all(b > 0 for b in bounds) and data["uncertainty"]["support_m"] > 0
    assert "ours: scale" in r.output
    assert data["seed"] == 0 and data["options"] == CalibrationOptions().to_dict()
    back = read_calibration(out)  # the io reader gives the same result and waypoints back
    assert np.array_equal(back.calibration.scale, data["scale"]) and back.waypoints is not None
    assert np.allclose(back.waypoints.positions, wps.positions)


@pytest.mark.parametrize("method", ["raw", "global-median"])
def test_baselines_through_the_cli(files, method):
    d, _ = files
    out = d / f"{method}.json"
    r = _run("--imagined", d / "imagined.ply", "--measured", d / "measured.pcd", "--hfov", 60,
             "--method", method, "--out", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    assert data["method"] == method and "waypoints" not in data


def _fails(r, message):
    assert r.exit_code == 1
    assert "Traceback" not in r.output
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], r.stderr


def test_bad_inputs_are_one_line_errors(files, tmp_path):
    d, _ = files
    (tmp_path / "broken.ply").write_bytes(b"ply\nformat nonsense\n")
    (tmp_path / "bad.json").write_text("{not json")
    world = Waypoints.from_arrays("world", [0.0, 1.0], np.zeros((2, 3)))
    write_waypoints(tmp_path / "world.json", world)
    write_cloud(tmp_path / "world.ply", PointCloud(np.ones((50, 3)), frame="world"))
    img, meas, out = d / "imagined.ply", d / "measured.pcd", tmp_path / "o.json"
    base = ["--imagined", img, "--measured", meas, "--out", out]
    _fails(
        _run("--imagined", tmp_path / "nope.ply", "--measured", meas, "--hfov", 60, "--out", out),
        "nope.ply: file not found",
    )
    _fails(
        _run("--imagined", tmp_path / "broken.ply", "--measured", meas, "--hfov", 60, "--out", out),
        "broken.ply",
    )
    _fails(
        _run("--imagined", tmp_path / "world.ply", "--measured", meas, "--hfov", 60, "--out", out),
        "'world' frame",
    )
    _fails(_run(*base, "--hfov", 0), "--hfov must be in (0, 180) degrees")
    _fails(_run(*base, "--hfov", 60, "--camera-hfov", 200), "--camera-hfov must be in")
    _fails(_run(*base, "--hfov", 60, "--method", "median"), "expected one of: ours, raw")
    _fails(_run(*base, "--hfov", 60, "--waypoints", tmp_path / "bad.json"), "bad.json: invalid JSON")
    _fails(_run(*base, "--hfov", 60, "--waypoints", tmp_path / "world.json"), "needs 'start'")
    assert not out.exists()  # nothing half-written


def test_output_cannot_overwrite_an_input(files):
    d, _ = files
    before = (d / "waypoints.json").read_bytes()
    r = _run("--imagined", d / "imagined.ply", "--measured", d / "measured.pcd", "--hfov", 60,
             "--waypoints", d / "waypoints.json", "--out", d / "waypoints.json")  # fmt: skip
    _fails(r, "output path is also an input")
    assert (d / "waypoints.json").read_bytes() == before


def test_options_file_and_seed_set_the_run_and_are_recorded(files, tmp_path):
    d, _ = files
    toml = tmp_path / "calib.toml"
    toml.write_text("seed = 4\n[search]\npoints = 400\n[icp.criteria]\nmax_iterations = 30\n")
    out = tmp_path / "gm.json"
    r = _run("--imagined", d / "imagined.ply", "--measured", d / "measured.pcd", "--hfov", 60,
             "--method", "global-median", "--options", toml, "--seed", 7, "--out", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    assert data["seed"] == 7  # the flag wins over the file
    options = data["options"]
    assert options["search"]["points"] == 400 and options["icp"]["criteria"]["max_iterations"] == 30
    assert data["options"]["stage2"]["refine_points"] == 3000  # left out: the default
    assert CalibrationOptions.from_dict(data["options"]).search == SearchOptions(points=400)


def test_bad_options_files_name_the_file_and_the_key(files, tmp_path):
    d, _ = files
    base = ["--imagined", d / "imagined.ply", "--measured", d / "measured.pcd", "--hfov", 60]
    out = tmp_path / "o.json"
    cases = {
        "[stage2]\nrefine_pionts = 10\n": "stage2.refine_pionts: unknown key",
        "[search]\ngrid = 2\n": "search.grid: must be an integer >= 3",
        "colour = 1\n": "colour: unknown key",
        "[search\n": "invalid TOML",
    }
    for i, (text, message) in enumerate(cases.items()):
        path = tmp_path / f"bad{i}.toml"
        path.write_text(text)
        _fails(_run(*base, "--options", path, "--out", out), f"{path}: ")
        _fails(_run(*base, "--options", path, "--out", out), message)
    _fails(_run(*base, "--options", tmp_path / "missing.toml", "--out", out), "missing.toml: file not found")
    assert not out.exists()


def test_show_options_prints_a_file_that_reads_back_as_the_defaults(tmp_path):
    r = runner.invoke(app, ["calibrate", "--show-options"])
    assert r.exit_code == 0, r.output
    assert "[stage2]" in r.output and "[icp.criteria]" in r.output and "# points per direction" in r.output
    path = tmp_path / "defaults.toml"
    path.write_text(r.output)
    from tadreamer.calibration.options import load_options

    assert load_options(path) == CalibrationOptions()
