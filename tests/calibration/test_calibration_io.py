"""The calibration JSON's one writer and reader (tadreamer.io.calibration): round trips and bad files."""

import json
import math

import numpy as np
import pytest

from tadreamer.calibration import (
    Calibration,
    CalibrationOptions,
    CalibrationWarning,
    KappaSource,
    MapUncertainty,
    Stage1Result,
    Stage2Options,
    WarningCode,
)
from tadreamer.errors import InputFileError, ValidationError
from tadreamer.frames import rotation_from_yaw
from tadreamer.io.calibration import (
    calibration_from_dict,
    calibration_to_dict,
    read_calibration,
    write_calibration,
)
from tadreamer.io.waypoints import waypoints_from_dict, waypoints_to_dict
from tadreamer.types import Waypoints

OPTIONS = CalibrationOptions(seed=5, stage2=Stage2Options(refine_points=4000))


def _calibration(**changes) -> Calibration:
    fields = {
        "method": "ours",
        "scale": [1.2, 0.9, 1.1],
        "rotation": rotation_from_yaw(math.radians(3.0)),
        "translation": [0.1, -0.02, 0.03],
        "stage1": Stage1Result(0.75, KappaSource.CAMERA_HFOV, [1.1, 0.825, 1.0], math.radians(70.0)),
        "rmse": 0.031,
        "overlap": 0.82,
        "iterations": 57,
        "converged": True,
        "warnings": (
            CalibrationWarning(WarningCode.UNOBSERVABLE_AXIS, "the z scale is poorly determined (kept)"),
            "kappa-fallback: kappa set to 1",  # the JSON string form is accepted too
        ),
        "timing": {"stage1_s": 0.2, "stage2_s": 0.5, "total_s": 0.75},
        "stage2_scale": [1.09, 1.09, 1.1],
        "inlier_distance": 0.05,
        "options": OPTIONS.to_dict(),
        "seed": OPTIONS.seed,
    }
    fields.update(changes)
    return Calibration(**fields)


def _waypoints() -> Waypoints:
    return Waypoints.from_arrays(
        "start",
        [0.0, 0.5, 1.0],
        [[0, 0, 0], [1.0, 0.2, 0.0], [2.0, 0.5, 0.8]],
        modes=["ground", "ground", "air"],
    )


def test_write_then_read_gives_the_same_calibration_and_waypoints(tmp_path):
    cal, wps = _calibration(), _waypoints()
    path = write_calibration(tmp_path / "calibration.json", cal, wps)
    back = read_calibration(path)
    assert back.calibration.to_dict() == cal.to_dict()
    assert np.array_equal(back.calibration.rotation, cal.rotation)
    codes = [w.code for w in back.calibration.warnings]
    assert codes == [WarningCode.UNOBSERVABLE_AXIS, WarningCode.KAPPA_FALLBACK]
    assert back.calibration.stage1.kappa_source is KappaSource.CAMERA_HFOV
    assert CalibrationOptions.from_dict(back.calibration.options) == OPTIONS and back.calibration.seed == 5
    assert back.waypoints is not None and back.waypoints.modes == wps.modes
    np.testing.assert_array_equal(back.waypoints.positions, wps.positions)
    data = json.loads(path.read_text())
    assert data["warnings"] == [
        "unobservable-axis: the z scale is poorly determined (kept)",
        "kappa-fallback: kappa set to 1",
    ]
    assert data["stage1"]["kappa_source"] == "camera-hfov"
    assert data["options"]["stage2"]["refine_points"] == 4000 and data["seed"] == 5
    assert data["waypoints"]["frame"] == "start"


def test_the_contract_keeps_its_keys():
    data = calibration_to_dict(_calibration())
    assert set(data) == {
        "method", "frame", "mapping", "scale", "rotation", "translation", "stage1", "stage2", "rmse",
        "overlap", "inlier_distance", "iterations", "converged", "warnings", "timing", "options", "seed",
        "uncertainty",  # issue 21: what each calibrated waypoint's uncertainty_m comes from (null: none)
    }  # fmt: skip
    assert set(data["stage1"]) == {"kappa", "kappa_source", "scale", "theta_deg", "search_scale", "rotation"}
    assert "waypoints" not in data and read_back(data).waypoints is None


def read_back(data):
    return calibration_from_dict(json.loads(json.dumps(data)))


def test_a_file_from_before_options_were_recorded_still_reads():
    data = calibration_to_dict(_calibration())
    del data["options"], data["seed"]
    back = read_back(data).calibration
    assert back.options == {} and back.seed is None


def test_non_finite_figures_are_null_and_come_back_as_nan(tmp_path):
    cal = _calibration(rmse=math.nan, overlap=math.nan, inlier_distance=math.nan)
    path = write_calibration(tmp_path / "c.json", cal)
    assert json.loads(path.read_text())["rmse"] is None
    assert math.isnan(read_calibration(path).calibration.rmse)


def test_waypoints_must_be_in_start():
    world = Waypoints.from_arrays("world", [0.0, 1.0], np.zeros((2, 3)))
    with pytest.raises(ValidationError, match="'start' frame"):
        calibration_to_dict(_calibration(), world)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("scale"), "lacks the key 'scale'"),
        (lambda d: d["warnings"].append("made-up: no such code"), "unknown calibration warning code"),
        (lambda d: d["stage1"].update(kappa_source="guess"), "unknown kappa_source 'guess'"),
        (lambda d: d.update(seed=1.5), "'seed' must be an integer"),
        (lambda d: d.update(options=[1, 2]), "'options' must be an object"),
        (lambda d: d.update(waypoints={"frame": "start"}), "'waypoints': waypoints file lacks"),
    ],
)
def test_bad_files_name_the_file_and_the_problem(tmp_path, edit, message):
    data = calibration_to_dict(_calibration(), _waypoints())
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputFileError, match=message) as info:
        read_calibration(path)
    assert str(info.value).startswith(str(path))


def test_not_an_object_or_not_json(tmp_path):
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(InputFileError, match="expected a calibration JSON object"):
        read_calibration(tmp_path / "list.json")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(InputFileError, match="invalid JSON"):
        read_calibration(tmp_path / "broken.json")


def _uncertainty() -> MapUncertainty:
    covariance = np.diag([1e-4, 4e-4, 9e-4, 1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4])
    return MapUncertainty(covariance, length=3.0, support_m=6.0, beyond_support=0.02, route_drift=0.05)


def test_calibrated_waypoints_state_their_bound_in_the_file(tmp_path):
    """Issue 21: ``waypoints.waypoints[i].uncertainty_m`` (95 %, m) beside each calibrated waypoint,
    and the record it comes from round-trips."""
    cal = _calibration(uncertainty=_uncertainty())
    calibrated = cal.apply_waypoints(_waypoints())
    bounds = calibrated.uncertainties
    assert np.all(np.isfinite(bounds)) and np.all(bounds > 0)
    np.testing.assert_allclose(bounds, cal.waypoint_uncertainty(_waypoints().positions))
    path = write_calibration(tmp_path / "calibration.json", cal, calibrated)
    data = json.loads(path.read_text())
    assert [w["uncertainty_m"] for w in data["waypoints"]["waypoints"]] == pytest.approx(bounds.tolist())
    back = read_calibration(path)
    assert back.calibration.to_dict() == cal.to_dict()
    assert back.waypoints is not None
    np.testing.assert_allclose(back.waypoints.uncertainties, bounds)
    np.testing.assert_allclose(back.calibration.waypoint_uncertainty(_waypoints().positions), bounds)


def test_a_file_from_before_the_bounds_still_reads():
    data = calibration_to_dict(_calibration(), _waypoints())
    del data["uncertainty"]
    back = read_back(data)
    assert back.calibration.uncertainty is None and back.waypoints is not None
    assert np.all(np.isnan(back.waypoints.uncertainties))
    assert all("uncertainty_m" not in w for w in waypoints_to_dict(back.waypoints)["waypoints"])
    assert np.all(np.isnan(back.calibration.apply_waypoints(_waypoints()).uncertainties))


def test_bad_bounds_name_the_waypoint():
    data = waypoints_to_dict(_waypoints())
    data["waypoints"][1]["uncertainty_m"] = -0.1
    with pytest.raises(ValidationError, match="waypoint 1: waypoint uncertainty_m must be a finite number"):
        waypoints_from_dict(data)
