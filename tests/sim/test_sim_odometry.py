"""Odometry drift grows with distance travelled and starts exact."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.errors import ValidationError
from tadreamer.sim.camera import body_pose
from tadreamer.sim.odometry import OdometryConfig, simulate_odometry


def test_odometry_is_exact_at_the_start_and_drifts_with_distance():
    poses = np.stack([body_pose((0.2 * k, 0.0, 0.25), 0.0) for k in range(51)])  # 10 m straight
    errors = []
    for seed in range(20):
        est = simulate_odometry(
            poses, OdometryConfig(translation_noise_per_m=0.02), np.random.default_rng(seed)
        )
        np.testing.assert_allclose(est[0], poses[0])
        errors.append(np.linalg.norm(est[:, :3, 3] - poses[:, :3, 3], axis=1))
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rms[10] < rms[50]
    assert 0.02 < rms[50] < 0.6
    still = simulate_odometry(np.stack([poses[0]] * 5), None, np.random.default_rng(0))
    np.testing.assert_allclose(still, np.stack([poses[0]] * 5))


def test_odometry_validates_input():
    with pytest.raises(ValidationError, match=r"shape \(K, 4, 4\)"):
        simulate_odometry(np.eye(4))
    with pytest.raises(ValidationError, match=">= 0"):
        OdometryConfig(translation_noise_per_m=-1.0)
