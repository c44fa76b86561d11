"""Odometry model: the robot's own pose estimates, with drift that grows with distance travelled.

Each step's true motion (translation and yaw change between consecutive body poses) is
corrupted by zero-mean Gaussian noise whose σ scales with the step length, then integrated, as
a wheel/visual-inertial odometry would. The first estimate equals the first true pose (the map
frame is anchored there), so ``T_world_start`` is exact and later poses drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, rotation_from_yaw, yaw_from_rotation

__all__ = ["OdometryConfig", "simulate_odometry"]


@dataclass(frozen=True)
class OdometryConfig:
    """Drift per metre travelled: position σ (m/m) and yaw σ (deg/m)."""

    translation_noise_per_m: float = 0.01
    yaw_noise_deg_per_m: float = 0.3

    def __post_init__(self) -> None:
        if self.translation_noise_per_m < 0 or self.yaw_noise_deg_per_m < 0:
            raise ValidationError("odometry noise levels must be >= 0")


def simulate_odometry(
    T_world_body: ArrayLike, config: OdometryConfig | None = None, rng: np.random.Generator | None = None
) -> FloatArray:
    """Estimated poses (K, 4, 4) for true level body poses (K, 4, 4) (yaw-only rotations)."""
    cfg = config or OdometryConfig()
    gen = rng if rng is not None else np.random.default_rng(0)
    T = np.asarray(T_world_body, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) == 0:
        raise ValidationError(f"body poses must have shape (K, 4, 4), but got {T.shape}")
    est = T.copy()
    yaw_est = yaw_from_rotation(T[0, :3, :3])
    pos_est = T[0, :3, 3].copy()
    for k in range(1, len(T)):
        step = T[k, :3, 3] - T[k - 1, :3, 3]
        length = float(np.linalg.norm(step))
        yaw_prev = yaw_from_rotation(T[k - 1, :3, :3])
        dyaw = yaw_from_rotation(T[k, :3, :3]) - yaw_prev
        # Motion in the previous body frame, re-applied from the drifting estimate.
        local = rotation_from_yaw(yaw_prev).T @ step
        local = local + gen.normal(0.0, cfg.translation_noise_per_m * length, 3)
        pos_est = pos_est + rotation_from_yaw(yaw_est) @ local
        yaw_est = yaw_est + dyaw + gen.normal(0.0, math.radians(cfg.yaw_noise_deg_per_m) * length)
        est[k, :3, :3] = rotation_from_yaw(yaw_est)
        est[k, :3, 3] = pos_est
    return est
