"""The stated bound on every calibrated waypoint (issue 21, decision 3): ``uncertainty_m``, a 95 %
radius from the fit's own uncertainty (block jackknife + design covariance), extrapolation beyond
the measured support and the route's own drift. Every test here fails on the code before issue 21
(there was no bound)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tadreamer.calibration import CalibrationOptions, MapUncertainty, UncertaintyOptions, calibrate
from tadreamer.calibration.uncertainty import spatial_blocks
from tadreamer.scaled_transform import ScaledTransform
from tadreamer.sim.fixtures.calibration_cases import make_case, staircase_case, staircase_route
from tadreamer.types import PointCloud, Waypoints

#: The fixtures' imagined route is the true one distorted exactly like the cloud: no drift to state.
EXACT_ROUTE = CalibrationOptions(uncertainty=UncertaintyOptions(route_drift=0.0))


def _calibrated(case, options=EXACT_ROUTE, measured=None):
    cal = calibrate(
        case.imagined, case.measured if measured is None else measured, case.image_hfov,
        camera_hfov=case.camera_hfov, options=options,
    )  # fmt: skip
    wps = cal.apply_waypoints(case.waypoints)
    errors = np.linalg.norm(wps.positions - case.true_waypoints.positions, axis=1)
    return cal, wps, errors


@pytest.mark.slow
def test_stated_bounds_cover_the_truth_on_cases_with_a_known_answer():
    """Over ten seeded synthetic cases (known map, exact route), ≥ 90 % of the calibrated waypoints
    lie within their stated 95 % radius, and the radius stays useful (a median under 4× the
    error). Measured: 91 %, median bound 0.13 m against 0.05 m; the misses are one case whose x
    scale is 7 % off without any warning."""
    errors, bounds = [], []
    for seed in range(10):
        case = make_case(seed, n_imagined=6000, n_measured=3000)
        _, wps, err = _calibrated(case)
        errors += list(err[1:])
        bounds += list(wps.uncertainties[1:])
    errors_a, bounds_a = np.array(errors), np.array(bounds)
    assert np.all(np.isfinite(bounds_a)) and np.all(bounds_a > 0)
    assert np.mean(errors_a <= bounds_a) >= 0.9, (errors_a, bounds_a)
    assert np.median(bounds_a) <= 4.0 * np.median(errors_a), (np.median(bounds_a), np.median(errors_a))


@pytest.mark.slow
def test_the_bound_grows_with_extrapolation_and_shrinks_with_more_measured_support():
    """The same case measured out to 8 m instead of its full 13 m: the far waypoints lie beyond
    what was measured and state a larger bound; along one ray the bound grows with the distance.
    (Cut to 5 m, the fit itself shrinks the imagined cloud onto the near points: docs/benchmarks.md.)"""
    case = make_case(0, n_imagined=6000, n_measured=3000)
    full, wps_full, _ = _calibrated(case)
    points = case.measured.points
    near = PointCloud(points[np.linalg.norm(points, axis=1) <= 8.0])
    short, wps_short, _ = _calibrated(case, measured=near)
    assert short.uncertainty is not None and full.uncertainty is not None
    assert short.uncertainty.support_m < 8.0 < full.uncertainty.support_m
    far = np.linalg.norm(wps_full.positions, axis=1) > short.uncertainty.support_m
    assert far.any() and np.all(wps_short.uncertainties[far] > wps_full.uncertainties[far])
    # along a ray from the camera, beyond what was measured (inside, the fit's radius is smallest
    # near the matched points' centroid, as a line fit's is)
    ray = np.outer(np.linspace(0.5, 60.0, 40), [1.0, 0.1, 0.0])
    beyond = np.linalg.norm(full.apply_points(ray), axis=1) > full.uncertainty.support_m
    radius = full.waypoint_uncertainty(ray[beyond])
    assert beyond.sum() > 5 and np.all(np.diff(radius) > 0)


def test_the_radius_adds_fit_extrapolation_and_route_drift_in_quadrature():
    """With no fit covariance, the radius is the route drift times the distance inside the
    support; beyond it the extrapolation term joins in quadrature."""
    identity = ScaledTransform.identity()
    unc = MapUncertainty(np.zeros((9, 9)), length=2.0, support_m=4.0, beyond_support=0.05, route_drift=0.03)
    points = np.array([[2.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    r = unc.radius(identity, points)
    assert r[0] == pytest.approx(0.03 * 2.0)
    assert r[1] == pytest.approx(math.hypot(0.03 * 10.0, 1.959963984540054 * 0.05 * 6.0))
    # a log-scale σ of 1 % on x alone: the fit's radius at 3 m (inside the support) is √χ²₃ · 3 cm
    cov = np.zeros((9, 9))
    cov[0, 0] = 1e-4
    fit_only = MapUncertainty(cov, length=2.0, support_m=4.0)
    chi = math.sqrt(7.814727903251178)
    assert fit_only.radius(identity, [[3.0, 0.0, 0.0]])[0] == pytest.approx(chi * 0.03)
    assert fit_only.radius(identity, [[0.0, 3.0, 0.0]])[0] == pytest.approx(0.0, abs=1e-12)


def test_spatial_blocks_split_the_pairs_into_equal_quantile_bins():
    rng = np.random.default_rng(0)
    points = rng.uniform([1.0, -3.0, -1.0], [9.0, 3.0, 1.0], (2700, 3))
    blocks = spatial_blocks(points, 3)
    _, counts = np.unique(blocks, return_counts=True)
    assert len(counts) == 27 and counts.min() > 30


@pytest.mark.slow
@pytest.mark.parametrize("scale", [[1.3, 1.25, 1.35], [0.8, 0.85, 0.7]])
def test_a_staircase_of_repeated_steps_is_flagged_or_bounded(scale):
    """Repeated steps are the known silent failure of issue 13 (a map that puts step k on step
    k + 1 is a local minimum; the held-out real staircase was off by 18.5 % with no warning).
    Whatever the fit does, a waypoint up the stairs that is off by more than 5 cm (a step is
    28 cm deep) lies within its stated bound, or the result carries a voiding warning. (These
    clean clouds calibrate within about 3 cm, so the case pins the bound's form, not a rescue.)"""
    imagined, measured, truth, image_hfov, camera_hfov = staircase_case(1, scale)
    cal = calibrate(imagined, measured, image_hfov, camera_hfov=camera_hfov, options=EXACT_ROUTE)
    true_route = staircase_route()
    imagined_route = (true_route - truth.translation) @ truth.rotation / truth.scale
    wps = cal.apply_waypoints(Waypoints.from_arrays("start", np.arange(len(true_route)), imagined_route))
    errors, bounds = np.linalg.norm(wps.positions - true_route, axis=1), wps.uncertainties
    assert np.all(np.isfinite(bounds)) and np.all(bounds > 0)
    silent = (errors > 0.05) & (errors > bounds)
    assert cal.must_not_use or not silent.any(), (errors, bounds)
    # the bound grows up the stairs, beyond the measured steps' reach (the top is at 3.7 m)
    assert bounds[-1] > bounds[len(bounds) // 2]
