"""A cold calibration fits the part of the grown map the imagining camera looks at.

A re-imagination mid-route calibrates its new imagined cloud cold against the map grown along the
route, most of which lies behind or beside the new first camera; against all of it the
calibration was voided (square seed 0, slope seed 1). The synthetic case (known answer) gets a
copy of its scene behind the camera, as a map holds what the robot saw before it turned."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tadreamer.calibration import calibrate
from tadreamer.errors import ValidationError
from tadreamer.mission.recalibrate import recalibrate
from tadreamer.mission.view import in_view
from tadreamer.sim.fixtures.calibration_cases import make_case

#: About the z axis by 180°: the scene as seen before the robot turned round.
BEHIND = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def grown():
    case = make_case(1, n_imagined=4000, n_measured=3000)
    frame = case.measured.points
    behind = frame @ BEHIND.T
    return case, np.vstack([frame, behind, behind * [1.3, 1.3, 1.0] + [-3.0, 0.0, 0.0]])


def test_in_view_keeps_the_points_in_front_within_half_the_hfov():
    pts = np.array([[1.0, 0.0, 0.0], [1.0, 0.9, 0.5], [1.0, -1.1, -0.2], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    kept = in_view(pts, math.radians(90.0))
    np.testing.assert_array_equal(kept, pts[:2])
    assert in_view(np.zeros((0, 3)), 1.0).shape == (0, 3)
    with pytest.raises(ValidationError, match="hfov"):
        in_view(pts, 0.0)


def test_a_cold_recalibration_against_a_grown_map_fits_what_the_camera_sees(grown):
    case, measured = grown
    whole = calibrate(case.imagined.points, measured, case.image_hfov, camera_hfov=case.camera_hfov)
    assert whole.must_not_use  # the whole map: what re-imaginations were calibrated against
    recal = recalibrate(case.imagined.points, measured, case.image_hfov, camera_hfov=case.camera_hfov)
    cal = recal.calibration
    assert recal.how == "cold" and not cal.must_not_use
    assert recal.measured_points < len(measured) // 2
    np.testing.assert_allclose(cal.scale, case.truth.scale, rtol=0.03)
