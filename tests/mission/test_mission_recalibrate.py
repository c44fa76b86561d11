"""Re-calibrations of a route after the robot leaves the spot it was imagined from do not drift.

On square seed 0 (and square+person seed 0) a re-imagined route's later re-calibrations drifted:
the warm steps' overlap fell to 12-24 % once the map near the route ahead held much the new
imagined cloud never covered, each fell back to a cold calibration on the grown map in the
camera's view, and those stretched the imagined cloud over it (scale 1.4 → 3.8 while the sim's
linear truth was 0.96). Synthetic cases with a known answer: the grown map is the frame plus what
other viewpoints measured beyond it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tadreamer.calibration import CalibrationOptions, WarningOptions
from tadreamer.mission.recalibrate import recalibrate
from tadreamer.sim.fixtures.calibration_cases import make_case


@pytest.fixture(scope="module")
def case():
    return make_case(1, n_imagined=4000, n_measured=3000)


@pytest.fixture(scope="module")
def cold(case):
    frame = case.measured.points
    return recalibrate(case.imagined.points, frame, case.image_hfov, camera_hfov=case.camera_hfov)


def _beyond(frame: np.ndarray, factor: float) -> np.ndarray:
    """The frame's scene again, ``factor`` times as far along the same rays: returns other
    viewpoints measured in the camera's view beyond what it saw itself."""
    return frame * factor


def test_a_cold_recalibration_fits_the_frame_the_route_was_imagined_from(case, cold):
    frame = case.measured.points
    grown = np.vstack([frame, _beyond(frame, 2.0), _beyond(frame, 2.6)])
    recal = recalibrate(
        case.imagined.points, grown, case.image_hfov, camera_hfov=case.camera_hfov, frame=frame
    )
    assert recal.how == "cold" and not recal.calibration.must_not_use
    assert recal.measured_points == len(frame)
    np.testing.assert_allclose(recal.calibration.scale, cold.calibration.scale, rtol=1e-9)
    np.testing.assert_allclose(recal.calibration.scale, case.truth.scale, rtol=0.03)


def _min_overlap(value: float) -> CalibrationOptions:
    return replace(CalibrationOptions(), warnings=replace(WarningOptions(), min_overlap=value))


def test_a_warm_step_short_of_overlap_keeps_the_last_calibration_where_the_view_agrees(case, cold):
    previous = cold.calibration
    # the minimum between the warm pairs' overlap (87 %) and the imagining view's (90 %): the
    # support near the route moved off the imagined cloud, the map where it was imagined agrees
    assert not previous.must_not_use and previous.overlap < 0.89
    recal = recalibrate(
        case.imagined.points, case.measured.points, case.image_hfov, camera_hfov=case.camera_hfov,
        previous=previous, options=_min_overlap(0.89),
    )  # fmt: skip
    assert recal.how.startswith("warm (kept the last: low-overlap"), recal.how
    assert recal.how.endswith("% in the imagining camera's view)")
    assert recal.calibration is previous


def test_a_warm_step_short_of_overlap_in_the_view_too_is_voided(case, cold):
    # the map disagrees with the imagination where it was imagined (a wall put on the route):
    # voided, so the loop re-imagines; no cold calibration on the grown map
    recal = recalibrate(
        case.imagined.points, case.measured.points, case.image_hfov, camera_hfov=case.camera_hfov,
        previous=cold.calibration, options=_min_overlap(0.95),
    )  # fmt: skip
    assert recal.how.startswith("warm (") and recal.calibration.must_not_use, recal.how
    assert recal.calibration is not cold.calibration


def test_uncovered_returns_drag_a_warm_step_and_it_keeps_the_last_calibration(case, cold):
    previous = cold.calibration
    # the map holds the scene behind the camera too (what the robot saw before it turned): the
    # imagined cloud covers none of it, and the one common factor is pulled toward it
    behind = case.measured.points @ np.diag([-1.0, -1.0, 1.0])
    grown = np.vstack([case.measured.points, behind, behind * 1.1])
    _assert_keeps_the_last(case, grown, previous)


def test_a_warm_step_that_jumps_in_scale_keeps_the_last_calibration(case, cold):
    previous = cold.calibration
    factor = 1.6  # a map 1.6 times as large: the warm step's one common factor would follow it
    _assert_keeps_the_last(case, case.measured.points * factor, previous)


def _assert_keeps_the_last(case, measured, previous):
    """The warm step on ``measured`` refuses its scale jump and keeps ``previous``."""
    recal = recalibrate(
        case.imagined.points, measured, case.image_hfov, camera_hfov=case.camera_hfov,
        previous=previous,
    )  # fmt: skip
    assert recal.how.startswith("warm (kept the last: the scale moved by a factor"), recal.how
    assert recal.calibration is previous


def test_a_small_warm_step_is_taken(case, cold):
    previous = cold.calibration
    measured = case.measured.points * 1.05
    recal = recalibrate(
        case.imagined.points, measured, case.image_hfov, camera_hfov=case.camera_hfov, previous=previous
    )
    assert recal.how == "warm"
    ratio = recal.calibration.scale / previous.scale
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)  # one common factor on the last ratios
    assert 1.02 < ratio[0] < 1.08
