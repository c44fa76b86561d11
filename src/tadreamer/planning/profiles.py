"""Rest-to-rest straight moves with a minimum-jerk profile: vertical take-off, landing, turns in place.

Position along the move is ``start + (end − start) · σ(t/T)`` with σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵, so
velocity and acceleration are zero at both ends. Peak speed is 1.875·L/T and peak acceleration
5.7735·L/T², which fixes the shortest T for given limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from tadreamer.frames import FloatArray

__all__ = ["RestToRest", "min_jerk_fraction", "rest_to_rest"]

PEAK_SPEED = 1.875
PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)


def min_jerk_fraction(tau: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """σ, dσ/dτ, d²σ/dτ² of the minimum-jerk blend at τ ∈ [0, 1] (clamped)."""
    t = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    s = t**3 * (10 - 15 * t + 6 * t * t)
    ds = 30 * t**2 * (1 - t) ** 2
    dds = 60 * t * (1 - t) * (1 - 2 * t)
    return s, ds, dds


@dataclass(frozen=True, eq=False)
class RestToRest:
    """Straight move start → end (3,) m in ``duration`` s, at rest at both ends."""

    start: FloatArray
    end: FloatArray
    duration: float

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration (m, 3) at local times t (m,) s."""
        T = self.duration
        s, ds, dds = min_jerk_fraction(np.asarray(t, dtype=np.float64).reshape(-1) / T)
        d = (self.end - self.start)[None, :]
        return self.start[None, :] + s[:, None] * d, ds[:, None] * d / T, dds[:, None] * d / T**2


def rest_to_rest(
    start: FloatArray, end: FloatArray, speed: float, acceleration: float, minimum: float = 0.0
) -> RestToRest:
    """The fastest minimum-jerk move within ``speed`` and ``acceleration`` (at least ``minimum`` s)."""
    L = float(np.linalg.norm(np.asarray(end) - np.asarray(start)))
    T = max(PEAK_SPEED * L / speed, math.sqrt(PEAK_ACCELERATION * L / acceleration), minimum, 1e-3)
    return RestToRest(np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64), T)
