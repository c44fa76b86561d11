"""Two-stage anisotropic scale calibration of an imagined cloud against a measured metric cloud.

``calibrate(imagined, measured, image_hfov, method="ours")`` returns a :class:`Calibration` whose
map ``q = R·diag(scale)·p + t`` takes imagined ``start`` points to metric ``start`` points.
Methods: ``ours`` (the paper's two stages), baselines ``raw``, ``global-median``, ``isotropic``,
ablations ``stage1-only``, ``stage2-only``. Depth metrics (MADE, MARDE) live in
:mod:`tadreamer.calibration.depth_metrics`.
"""

from tadreamer.calibration.api import calibrate
from tadreamer.calibration.correspondences import MeasuredCloud, prepare_measured
from tadreamer.calibration.depth_metrics import DepthErrors, depth_errors, render_depth
from tadreamer.calibration.icp import IcpIteration
from tadreamer.calibration.options import (
    CalibrationOptions,
    ConvergenceCriteria,
    CorrespondenceOptions,
    IcpOptions,
    LevellingOptions,
    ScaleOptions,
    SearchOptions,
    Stage2Options,
    UncertaintyOptions,
    WarningOptions,
    options_toml,
)
from tadreamer.calibration.registry import METHODS, get_method, list_methods
from tadreamer.calibration_record import (
    Calibration,
    CalibrationWarning,
    KappaSource,
    MapUncertainty,
    Stage1Result,
    WarningCode,
)
from tadreamer.scaled_transform import ScaledTransform

__all__ = [
    "METHODS",
    "Calibration",
    "CalibrationOptions",
    "CalibrationWarning",
    "ConvergenceCriteria",
    "CorrespondenceOptions",
    "DepthErrors",
    "IcpIteration",
    "IcpOptions",
    "KappaSource",
    "LevellingOptions",
    "MapUncertainty",
    "MeasuredCloud",
    "ScaleOptions",
    "ScaledTransform",
    "SearchOptions",
    "Stage1Result",
    "Stage2Options",
    "UncertaintyOptions",
    "WarningCode",
    "WarningOptions",
    "calibrate",
    "depth_errors",
    "get_method",
    "list_methods",
    "options_toml",
    "prepare_measured",
    "render_depth",
]
