"""The calibrate stage in memory (no run folder) and its result's folder form, read back whole."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tadreamer.calibration import CalibrationOptions, prepare_measured
from tadreamer.calibration.stage import calibrate_candidate
from tadreamer.errors import InputFileError
from tadreamer.io.calibrate_result import read_calibrate_result, write_calibrate_result
from tadreamer.io.feedback import Grounding
from tadreamer.io.tof import TofImage
from tadreamer.sim.fixtures.calibration_cases import make_case
from tadreamer.types import Intrinsics


@pytest.fixture(scope="module")
def case():
    return make_case(3, n_imagined=3000, n_measured=2000)


def test_the_calibrate_stage_runs_in_memory_on_a_prepared_cloud(case):
    options = CalibrationOptions()
    prepared = prepare_measured(case.measured, options)
    a = calibrate_candidate(case.imagined, case.waypoints, case.image_hfov, prepared, method="global-median")
    b = calibrate_candidate(
        case.imagined, case.waypoints, case.image_hfov, case.measured, method="global-median"
    )
    # a prepared cloud (reused across candidates) gives the same map as a fresh one
    np.testing.assert_array_equal(a.calibration.scale, b.calibration.scale)
    assert a.grounding is None and a.usable  # judging is the caller's
    assert a.imagined_points == len(case.imagined) and a.measured_points == len(case.measured)
    np.testing.assert_allclose(a.waypoints.positions, a.calibration.apply_points(case.waypoints.positions))
    assert a.image_hfov_deg == pytest.approx(math.degrees(case.image_hfov)) and a.depth is None


def test_a_calibrate_result_round_trips_through_its_folder(case, tmp_path):
    K = Intrinsics.from_fov(math.radians(70.0), 16, 12)
    tof = TofImage(np.full((12, 16), 2.0, np.float32), K, np.eye(4))
    result = calibrate_candidate(
        case.imagined, case.waypoints, case.image_hfov, case.measured, method="global-median", tof=tof
    )
    import dataclasses

    judged = dataclasses.replace(result, grounding=Grounding(True, (), ("kappa-fallback: …",)))
    write_calibrate_result(tmp_path, judged)
    back = read_calibrate_result(tmp_path)
    np.testing.assert_array_equal(back.calibration.scale, result.calibration.scale)
    assert back.grounding == judged.grounding and back.depth is not None
    assert set(back.depth) == {"before", "after", "reference"}
    assert back.depth_images is not None and back.depth_images.reference.shape == (12, 16)
    assert [w.axis for w in back.calibration.warnings] == [w.axis for w in result.calibration.warnings]
    (tmp_path / "metrics.json").write_text('{"warnings": []}')
    with pytest.raises(InputFileError, match=r"metrics\.json"):
        read_calibrate_result(tmp_path)
