"""The calibration map ``q = R · diag(s) · p + t`` from imagined ``start`` points to metric ones."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, as_rotation

__all__ = ["ScaledTransform", "rotation_angle"]


@dataclass(frozen=True, eq=False)
class ScaledTransform:
    """Per-axis scale, then rotation, then translation (metres): ``q = R · diag(scale) · p + t``.

    ``scale`` (3,) > 0 acts along the imagined ``start`` axes (x forward, y left, z up);
    ``rotation`` (3, 3) and ``translation`` (3,) then place the scaled points in the measured
    cloud's ``start`` frame.
    """

    scale: FloatArray
    rotation: FloatArray
    translation: FloatArray

    def __post_init__(self) -> None:
        s = np.asarray(self.scale, dtype=np.float64).reshape(-1)
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValidationError(f"scale must be 3 finite values > 0, but got {s.tolist()}")
        R = as_rotation(self.rotation, "calibration rotation", atol=1e-5)
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValidationError(f"translation must be 3 finite values, but got {t.tolist()}")
        for arr in (s, R, t):
            arr.setflags(write=False)
        object.__setattr__(self, "scale", s)
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)

    @classmethod
    def identity(cls) -> ScaledTransform:
        return cls(np.ones(3), np.eye(3), np.zeros(3))

    @classmethod
    def from_scale(cls, scale: ArrayLike) -> ScaledTransform:
        """Scale only (no rotation, no translation): what stage 1 estimates."""
        return cls(np.asarray(scale, dtype=np.float64), np.eye(3), np.zeros(3))

    def apply(self, points: ArrayLike) -> FloatArray:
        """Map (N, 3) imagined points to (N, 3) metric points."""
        p = np.asarray(points, dtype=np.float64)
        return (p * self.scale) @ self.rotation.T + self.translation

    def apply_directions(self, vectors: ArrayLike) -> FloatArray:
        """Map (N, 3) direction vectors (no translation, not normalised): ``R · diag(s) · v``."""
        return (np.asarray(vectors, dtype=np.float64) * self.scale) @ self.rotation.T

    def jacobian(self, points: ArrayLike, length: float = 1.0) -> FloatArray:
        """(N, 3, 9) ∂q/∂(log s, rotation vector, t / length) at imagined points (N, 3).

        The rotation vector ω perturbs on the left (R → exp([ω]×)·R), so ∂q/∂ω = −[R·S·p]×;
        ``length`` makes the translation block dimensionless like the other two."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        scaled = p * self.scale
        x, y, z = (scaled @ self.rotation.T).T
        J = np.zeros((len(p), 3, 9))
        J[:, :, :3] = scaled[:, None, :] * self.rotation[None, :, :]  # ∂q/∂log s_k = s_k p_k R e_k
        J[:, 0, 4], J[:, 0, 5] = z, -y
        J[:, 1, 3], J[:, 1, 5] = -z, x
        J[:, 2, 3], J[:, 2, 4] = y, -x
        J[:, :, 6:] = length * np.eye(3)
        return J

    def change_from(self, other: ScaledTransform, length: float) -> float:
        """Largest parameter change to ``other``: |Δ log s|, rotation angle (rad), |Δt| / length."""
        ds = float(np.max(np.abs(np.log(self.scale / other.scale))))
        dr = rotation_angle(self.rotation @ other.rotation.T)
        dt = float(np.linalg.norm(self.translation - other.translation)) / max(length, 1e-12)
        return max(ds, dr, dt)

    def __repr__(self) -> str:
        angle = np.degrees(rotation_angle(self.rotation))
        return (
            f"ScaledTransform(scale={np.round(self.scale, 4).tolist()}, rotation={angle:.3f}°, "
            f"translation={np.round(self.translation, 4).tolist()} m)"
        )


def rotation_angle(R: ArrayLike) -> float:
    """Angle (rad, in [0, π]) of a rotation matrix."""
    return float(Rotation.from_matrix(np.asarray(R, dtype=np.float64)).magnitude())
