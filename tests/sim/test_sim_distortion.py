"""The imagination error model: exactly invertible when noise is off, seeded draws otherwise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tadreamer.errors import ValidationError
from tadreamer.frames import M_START_CAM, transform_points
from tadreamer.reconstruct import fuse_reconstruction
from tadreamer.sim.distortion import (
    Distortion,
    DistortionConfig,
    decompose_linear,
    distortion_preset,
    fit_linear_map,
    movable_groups,
)
from tadreamer.sim.imagination import simulate_candidate
from tadreamer.sim.scenarios import get_scenario

R_ERR = Rotation.from_rotvec(np.radians([1.5, -2.5, 3.0])).as_matrix()


def _valid_truth(imagination, frame=None):
    tp = imagination.true_points if frame is None else imagination.true_points[frame : frame + 1]
    flat = tp.reshape(-1, 3)
    return flat[np.isfinite(flat).all(axis=1)]


def test_linear_distortion_is_recovered_exactly_without_noise(small_imagination):
    d = Distortion(scale=np.array([1.35, 0.8, 1.12]), rotation=R_ERR)
    im = simulate_candidate(get_scenario("red-box-1"), seed=3, distortion=d, config=small_imagination)
    cloud = fuse_reconstruction(im.reconstruction, stride=1)
    truth = _valid_truth(im)
    np.testing.assert_allclose(cloud.points, truth @ d.linear.T, rtol=2e-6, atol=2e-6)  # float32 depth
    B, b = fit_linear_map(truth, cloud.points)
    scale, R = decompose_linear(B)
    np.testing.assert_allclose(scale, [1.35, 0.8, 1.12], rtol=1e-6)
    np.testing.assert_allclose(R, R_ERR, atol=1e-6)
    np.testing.assert_allclose(b, 0.0, atol=1e-5)
    # the ideal calibration q = R·diag(1/scale)·p̂ undoes it
    np.testing.assert_allclose(cloud.points @ d.linear_inverse.T, truth, rtol=1e-5, atol=1e-5)


def test_focal_error_drift_and_depth_warp_are_recovered_exactly_without_noise(small_imagination):
    d = Distortion(
        scale=np.array([1.2, 1.1, 0.9]), rotation=R_ERR, focal_error=1.17, focal_drift=0.08,
        focal_tracking=0.5, depth_gamma=0.9, depth_reference=2.0, route="independent",
    )  # fmt: skip  # route on A alone: every frame undoes to A·p (the tie: test_sim_imagination)
    im = simulate_candidate(get_scenario("kfc"), seed=1, distortion=d, config=small_imagination)
    rec = im.reconstruction
    f_true = small_imagination.camera.intrinsics.fx
    T = small_imagination.duration_s
    for K_rep, K_ren, t in zip(rec.intrinsics, im.render_intrinsics, rec.times, strict=True):
        assert K_ren.fx / f_true == pytest.approx(1.0 + 0.08 * t / T, rel=1e-12)
        assert K_rep.fx / f_true == pytest.approx(1.17 * (1.0 + 0.5 * 0.08 * t / T), rel=1e-12)
    assert math.degrees(rec.intrinsics[0].hfov) == pytest.approx(
        math.degrees(2 * math.atan(math.tan(math.radians(40.0)) / 1.17)), rel=1e-9
    )
    # γ from the reported depth against the imagined depth of the true points (cam-z of A·p)
    i = 4
    p_hat = _valid_truth(im, i) @ d.linear.T
    R_i = im.T_start_cam_true[i, :3, :3]
    c_hat = d.linear @ im.T_start_cam_true[i, :3, 3]
    z_hat = ((p_hat - c_hat) @ R_i)[:, 2]
    warped = rec.depth[i][rec.depth[i] > 0].astype(np.float64)
    gamma = np.linalg.lstsq(np.log(z_hat / 2.0)[:, None], np.log(warped / 2.0), rcond=None)[0][0]
    assert gamma == pytest.approx(0.9, abs=1e-5)
    np.testing.assert_allclose(d.unwarp_depth(warped), z_hat, rtol=2e-6)
    # undoing warp and intrinsics gives back A·p exactly in every frame
    M = M_START_CAM
    for k in range(len(rec)):
        K = im.render_intrinsics[k]
        valid = rec.depth[k] > 0
        v, u = np.nonzero(valid)
        z = d.unwarp_depth(rec.depth[k][valid].astype(np.float64))
        p_cam = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=1)
        p = transform_points(rec.T_cam0_cam[k], p_cam) @ M.T
        np.testing.assert_allclose(p, _valid_truth(im, k) @ d.linear.T, rtol=1e-5, atol=1e-5)


def test_warp_round_trip_and_identity():
    d = Distortion(depth_gamma=0.85, depth_reference=3.0)
    x = np.array([0.0, 0.3, 3.0, 17.0])
    np.testing.assert_allclose(d.unwarp_depth(d.warp_depth(x)), x, rtol=1e-12)
    assert d.warp_depth(np.array([3.0]))[0] == pytest.approx(3.0)
    ident = Distortion.identity()
    np.testing.assert_array_equal(ident.linear, np.eye(3))


def test_sampling_is_seeded_and_inside_the_configured_ranges():
    scene = get_scenario("notice").scene
    cfg = DistortionConfig()
    a = Distortion.sample(cfg, scene, np.random.default_rng(11))
    b = Distortion.sample(cfg, scene, np.random.default_rng(11))
    c = Distortion.sample(cfg, scene, np.random.default_rng(12))
    assert a.to_dict() == b.to_dict() != c.to_dict()
    draws = [Distortion.sample(cfg, scene, np.random.default_rng(s)) for s in range(40)]
    scales = np.array([x.scale for x in draws])
    lo, hi = cfg.depth_scale[0] / 1.15, cfg.depth_scale[1] * 1.15
    assert scales.min() >= lo and scales.max() <= hi
    assert all(cfg.focal_error[0] <= x.focal_error <= cfg.focal_error[1] for x in draws)
    angles = [math.degrees(Rotation.from_matrix(x.rotation).magnitude()) for x in draws]
    assert max(angles) <= cfg.rotation_deg + 1e-9
    assert any(x.hallucinated for x in draws) and any(x.vanished for x in draws)
    assert noiseless_has_no_noise(draws[0].noiseless())


def noiseless_has_no_noise(d: Distortion) -> bool:
    return d.depth_noise == d.depth_field_noise == d.focal_jitter == d.pose_translation_noise == 0.0


def test_movable_groups_exclude_structure_and_targets():
    groups = movable_groups(get_scenario("kfc").scene)
    flat = {n for g in groups for n in g}
    assert "planter0" in flat and "kfc-sign" not in flat
    assert not any("stairs" in n or "facade" in n or "terrace" in n for n in flat)
    assert ("tree0/trunk", "tree0/crown") in movable_groups(get_scenario("slope").scene)


def test_config_and_realisation_validation():
    with pytest.raises(ValidationError, match="depth_scale must be a range"):
        DistortionConfig(depth_scale=(2.0, 1.0))
    with pytest.raises(ValidationError, match="vanish_probability must be in"):
        DistortionConfig(vanish_probability=2.0)
    with pytest.raises(ValidationError, match="scale must be 3 positive"):
        Distortion(scale=np.array([1.0, -1.0, 1.0]))


def test_presets():
    scene = get_scenario("notice").scene
    none = Distortion.sample(distortion_preset("none"), scene, np.random.default_rng(0))
    np.testing.assert_allclose(none.scale, 1.0)
    np.testing.assert_allclose(none.rotation, np.eye(3), atol=1e-12)
    assert none.focal_error == 1.0 and not none.hallucinated and not none.vanished
    linear = Distortion.sample(distortion_preset("linear"), scene, np.random.default_rng(0))
    assert noiseless_has_no_noise(linear) and linear.depth_gamma == 1.0 and not linear.hallucinated
    assert not np.allclose(linear.scale, 1.0)
    with pytest.raises(ValidationError, match="unknown distortion preset 'wild'; expected one of: default"):
        distortion_preset("wild")
