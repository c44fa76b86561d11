"""Which scale axis the pairs cannot tell from a translation (or a turn): the information matrix.

For fixed pairs, the Gauss–Newton information matrix of the data term Σ w‖R·diag(s)·p + t − q‖²
in the parameters (log s (3), rotation vector (3), t / L (3), L a length of the scene, so all
nine are dimensionless) says how sharply the pairs fix each combination of parameters. A view
that is mostly ground fixes s_z·ĥ − t_z (where the ground is) but barely s_z alone: the matrix
then has one eigenvalue far below the others, along a direction that is mostly log s_z (with
t_z and a little pitch). This is the degeneracy test of Zhang, Kaess & Singh (ICRA 2016, "On
degeneracy of optimization-based state estimation problems"), applied to the scale axes: stage 2
keeps such an axis at its stage-1 value, which was fitted with t = 0 as the shared first camera
demands, instead of letting the translation take it anywhere along the valley.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tadreamer.calibration.correspondences import PairSet
from tadreamer.calibration_record import CalibrationWarning, WarningCode
from tadreamer.frames import FloatArray
from tadreamer.scaled_transform import ScaledTransform

__all__ = ["pair_information", "weak_scale_axes"]

AXES = "xyz"
#: A weak direction is put down to a scale axis when that log-scale component dominates it.
_DOMINANT = 0.7


def pair_information(pairs: PairSet, transform: ScaledTransform, length: float) -> FloatArray:
    """(9, 9) JᵀWJ of the residuals R·diag(s)·p + t − q in (log s, rotation vector, t / length)."""
    J = transform.jacobian(pairs.source, length)
    return np.einsum("n,nij,nik->jk", pairs.weights, J, J)


def weak_scale_axes(
    information: FloatArray, ratio: float
) -> tuple[NDArray[np.bool_], list[CalibrationWarning]]:
    """Scale axes that lie along a direction with under ``ratio`` × the median eigenvalue, and warnings."""
    values, vectors = np.linalg.eigh(information)
    reference = float(np.median(values))
    flagged = np.zeros(3, dtype=bool)
    warnings: list[CalibrationWarning] = []
    if reference <= 0:
        return flagged, warnings
    for value, vector in zip(values, vectors.T, strict=True):
        if value >= ratio * reference:
            break
        k = int(np.argmax(np.abs(vector[:3])))
        if abs(vector[k]) >= _DOMINANT and not flagged[k]:
            flagged[k] = True
            warnings.append(
                CalibrationWarning(
                    WarningCode.UNOBSERVABLE_AXIS,
                    f"the pairs fix the {AXES[k]} scale only together with the translation "
                    f"(information {value / reference:.3g} of the median direction); the {AXES[k]} scale "
                    "is poorly determined",
                    axis=AXES[k],
                )
            )
    return flagged, warnings
