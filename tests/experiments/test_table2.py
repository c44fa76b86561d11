"""Table II in simulation: aggregation maths, and the benchmark end to end on one small scenario."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tadreamer.errors import ValidationError
from tadreamer.experiments.table2 import Table2Cell, Table2Config, Table2Result, parse_list, run_table2
from tadreamer.sim.camera import CameraConfig
from tadreamer.sim.distortion import Distortion
from tadreamer.sim.imagination import ImaginationConfig
from tadreamer.sim.tof import ToFConfig


def _cell(scenario: str, method: str, made: float, marde: float) -> Table2Cell:
    return Table2Cell(scenario, method, made, marde, 100, (1.0, 1.0, 1.0), 0.1, True, (), 0.0)


def test_mean_row_and_reductions_follow_the_paper_definitions():
    cfg = Table2Config(scenarios=("slope", "kfc"), methods=("raw", "ours"))
    cells = (
        _cell("slope", "raw", 4.0, 200.0), _cell("kfc", "raw", 2.0, 100.0),
        _cell("slope", "ours", 0.4, 30.0), _cell("kfc", "ours", 0.2, 15.0),
    )  # fmt: skip
    result = Table2Result(cfg, cells, (), "2026-01-01T00:00:00+00:00", "test cpu", 1.0)
    assert result.mean("raw") == (3.0, 150.0)
    assert result.mean("ours") == pytest.approx((0.3, 22.5))
    assert result.reduction("raw") == pytest.approx((90.0, 85.0))
    md = result.to_markdown()
    assert "| slope | 4.000 / 200.00 | 0.400 / 30.00 |" in md
    assert "**3.000 / 150.00**" in md and "vs DA3 (raw): 90.0% / 85.0%" in md
    data = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert data["reduction_of_ours_percent"]["raw"]["made"] == pytest.approx(90.0)
    assert data["source"] == "sim"


def test_config_validation():
    with pytest.raises(ValidationError, match="must include 'ours'"):
        Table2Config(methods=("raw",))
    with pytest.raises(ValidationError, match="unknown or no scenarios"):
        Table2Config(scenarios=("moon",))
    with pytest.raises(ValidationError, match="unknown depth source"):
        Table2Config(depth_source="sideways")
    with pytest.raises(ValidationError, match="unknown methods \\['best'\\]"):
        parse_list("raw,best", ["raw", "ours"], "methods")
    assert parse_list(" raw , ours", ["raw", "ours"], "methods") == ("raw", "ours")


@pytest.mark.slow
def test_benchmark_end_to_end_on_a_small_scenario():
    pytest.importorskip("tadreamer.calibration")
    # Linear errors only: 40 % too large, lateral FoV error (κ = 0.87), vertical squash, 2° tilt.
    tilt = Rotation.from_rotvec(np.radians([1.0, -1.5, 0.8])).as_matrix()
    linear_only = Distortion(scale=np.array([1.4, 1.4, 1.25]), rotation=tilt, focal_error=0.87)
    cfg = Table2Config(
        scenarios=("notice",),
        methods=("raw", "global-median", "ours"),
        seed=4,
        distortion=linear_only,
        imagination=ImaginationConfig(camera=CameraConfig(width=128, height=96)),
        tof=ToFConfig(width=80, height=60),
        stride=2,
    )
    lines: list[str] = []
    result = run_table2(cfg, progress=lines.append)
    assert len(result.cells) == 3 and len(result.runs) == 1 and lines
    run = result.runs[0]
    assert run.measured_points > 2000 and run.imagined_points > 10000
    raw, ours = result.cell("notice", "raw"), result.cell("notice", "ours")
    assert raw.valid_pixels > 2000
    # with only linear errors, the paper's method must remove almost all of the depth error
    made, marde = result.reduction("raw")
    assert made > 85.0 and marde > 85.0, (raw, ours)
    assert result.reduction("global-median")[0] > 50.0, result.cells
    ideal = 1.0 / np.asarray(run.effective_scale)
    np.testing.assert_allclose(ours.scale[:2], ideal[:2], rtol=0.05)  # forward and lateral
    data = result.to_dict()
    assert data["config"]["distortion"]["fixed"]["focal_error"] == 0.87
    # cells keep the calibration JSON's "code: message" strings (the warnings are coded records)
    assert all(isinstance(w, str) and ": " in w for c in result.cells for w in c.warnings)
    json.dumps(data, allow_nan=False)
    # the linear oracle (ground truth, a reference): with only linear errors it inverts them exactly,
    # so what is left is the ToF noise and the z-buffer, below every method
    np.testing.assert_allclose(run.oracle_scale, ideal, rtol=1e-6)
    assert run.oracle_made_m <= min(c.made_m for c in result.cells) + 1e-9
    assert data["linear_oracle_mean"]["made_m"] == pytest.approx(run.oracle_made_m)
    # calibrated waypoints (camera centres) land near the true route; raw ones are 40 % too far
    assert ours.waypoint_error_m < 0.3 * raw.waypoint_error_m and ours.waypoint_dz_m < 0.1
    # the oracle's waypoints (a map fitted to frame 0's depth, not to the route): near the route,
    # but not a floor; ours, fitted to every frame's points, lands closer here
    assert run.oracle_waypoint_error_m < 0.3 * raw.waypoint_error_m
    assert data["linear_oracle_waypoint_mean_m"] == pytest.approx(run.oracle_waypoint_error_m)
    assert "linear oracle" in result.to_markdown() and "waypoint error" in result.to_markdown()
    # the route oracle (issue 21): the true route's best linear map, a floor for any map of the
    # route; with only linear errors and no pose noise it inverts the route exactly
    assert run.route_oracle_waypoint_error_m < 1e-6
    assert data["route_oracle_waypoint_mean_m"] == pytest.approx(run.route_oracle_waypoint_error_m)
    # every calibrated waypoint states its bound, and here the bound holds
    assert len(ours.waypoint_bounds_m) == len(ours.waypoint_errors_m) == 10
    assert ours.waypoint_bound_m == max(ours.waypoint_bounds_m)
    assert all(e <= b for e, b in zip(ours.waypoint_errors_m, ours.waypoint_bounds_m, strict=True))
    assert data["waypoint_coverage"]["ours"]["covered"] == 1.0
