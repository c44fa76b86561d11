"""The failure classes of issue 13, one test each: a depth scale several times off, a staircase
of repeated steps, an exact slope cloud (the grazing-ground estimator term is in
test_calibration_estimators.py, the exact low ground view in test_calibration_sim_identity.py).

The synthetic staircase and the several-times scale pass on the code before issue 13 as well
(the failures reported on held-out real staircases were not reproduced with these clean
clouds); they pin what the defaults do there. The paper preset test fails on that code (it had
no such preset).
"""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.calibration import CalibrationOptions, calibrate
from tadreamer.sim.distortion import Distortion, distortion_preset
from tadreamer.sim.fixtures.calibration_cases import make_case, staircase_case
from tadreamer.sim.scenarios import get_scenario


@pytest.mark.slow
def test_a_staircase_of_repeated_steps_keeps_its_scale():
    """Steps repeat every 0.28 m × 0.17 m: a map that puts step k on step k + 1 is a local
    minimum of point-to-point ICP. Ours lands within 2 % of the truth, with no warning."""
    imagined, measured, truth, image_hfov, camera_hfov = staircase_case(0, [1.3, 1.25, 1.35])
    cal = calibrate(imagined, measured, image_hfov, camera_hfov=camera_hfov)
    assert np.max(np.abs(cal.scale / truth.scale - 1.0)) < 0.02, cal.scale
    assert not cal.must_not_use


@pytest.mark.slow
@pytest.mark.parametrize("scale", [0.25, 3.0])
def test_a_depth_scale_several_times_off_is_recovered(scale):
    """The paper's raw DA3 is several times off in depth (Table II: MARDE 165 %); the global
    search covers such scales and ours lands within 3 %."""
    case = make_case(0, n_imagined=8000, n_measured=4000, scale_range=(scale, scale))
    cal = calibrate(case.imagined, case.measured, case.image_hfov, camera_hfov=case.camera_hfov)
    assert np.max(np.abs(cal.scale / case.truth.scale - 1.0)) < 0.03, cal.scale
    assert not cal.must_not_use


def test_the_paper_preset_is_several_times_off_and_inside_the_search():
    """Raw errors of the paper's magnitude: the x scale (the global one) several times too large."""
    config = distortion_preset("paper")
    assert config.depth_scale == (1.2, 5.0)
    scales = [
        Distortion.sample(config, get_scenario("square").scene, np.random.default_rng(s)).scale[0]
        for s in range(20)
    ]
    assert min(scales) >= 1.2 and max(scales) <= 5.0 and np.mean(np.abs(np.subtract(scales, 1.0))) > 1.0
    low, high = CalibrationOptions().search.scale_range  # calibration scale ≈ 1 / depth scale
    assert low <= 1 / 5.0 and high >= 1 / 1.2


@pytest.mark.slow
def test_an_exact_slope_cloud_keeps_its_waypoints():
    """``slope`` with no imagination error (the draws of ``tadreamer bench calibration
    --distortion none --seed 0``): the ground rises ahead, so point-to-point ICP can slide along
    it; it once stretched this cloud by 17 % and moved the waypoints by 1 m. The calibrated
    camera centres stay within the issue's 0.05 m."""
    from tadreamer.reconstruct import fuse_reconstruction, reconstruction_waypoints
    from tadreamer.sim.camera import camera_pose
    from tadreamer.sim.imagination import simulate_candidate
    from tadreamer.sim.scenarios import list_scenarios
    from tadreamer.sim.tof import ToFConfig, measure

    child = np.random.SeedSequence(0).spawn(len(list_scenarios()))[list_scenarios().index("slope")]
    imagine_seed, tof_seed = (int(v) for v in child.generate_state(2))
    scenario = get_scenario("slope")
    tof = measure(
        scenario.scene, camera_pose(scenario.T_world_start), ToFConfig(), np.random.default_rng(tof_seed)
    )
    imagined = simulate_candidate(scenario, seed=imagine_seed, distortion=distortion_preset("none"))
    cloud = fuse_reconstruction(imagined.reconstruction, stride=2)
    hfov = imagined.reconstruction.intrinsics[0].hfov
    cal = calibrate(cloud, tof.cloud_in_start(scenario.T_world_start), hfov, camera_hfov=hfov)
    centres = reconstruction_waypoints(imagined.reconstruction, imagined.timeline).positions[1:]
    off = np.linalg.norm(cal.apply_points(centres) - imagined.T_start_cam_true[1:, :3, 3], axis=1)
    assert float(np.mean(off)) < 0.05, (cal.scale, off)
    assert np.all(np.abs(cal.scale - 1.0) < 0.05), cal.scale
