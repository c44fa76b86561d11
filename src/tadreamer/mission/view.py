"""What the imagining camera saw: the measured points inside its horizontal field of view.

A cold calibration assumes the measured cloud is what the imagination's first camera sees (stage
1 compares the two clouds' spreads through the FoV ratio; stage 2's pose check expects the first
frames to share the camera). It fits the frame the route was imagined from
(:mod:`tadreamer.mission.recalibrate`), the part of it in that view. The whole grown map, which
surrounds the robot, voided every cold calibration of a re-imagined route (turned by 135-180°,
scales at their bounds, square seed 0 and slope seed 1), and even its part in that camera's view
reaches past the imagined cloud (older frames, other viewpoints: square seed 0's second
re-imagined route was stretched to scale 3.8). A warm step short of overlap near the route
ahead asks whether the map in this view still agrees with the last calibration.
"""

from __future__ import annotations

import math

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray

__all__ = ["in_view"]


def in_view(points: FloatArray, hfov: float) -> FloatArray:
    """The ``points`` (N, 3, ``start``: x forward, y left) within ``hfov`` / 2 (rad) of the
    first camera's optical axis horizontally, in front of it; the vertical extent is not cut
    (a level body's sensor sees the ground below its axis)."""
    if not (math.isfinite(hfov) and 0.0 < hfov < 2 * math.pi):
        raise ValidationError(f"hfov must be in (0, 2π) rad, but got {hfov}")
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    bearing = np.abs(np.arctan2(p[:, 1], p[:, 0]))
    return np.asarray(p[bearing <= hfov / 2], dtype=np.float64)
