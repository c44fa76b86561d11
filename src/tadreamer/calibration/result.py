"""The calibration result records (they live in the core, :mod:`tadreamer.calibration_record`,
because io and the planner share them; this module keeps the stage's import path)."""

from tadreamer.calibration_record import (
    Calibration,
    CalibrationWarning,
    KappaSource,
    MapUncertainty,
    Stage1Result,
    WarningCode,
)

__all__ = [
    "Calibration",
    "CalibrationWarning",
    "KappaSource",
    "MapUncertainty",
    "Stage1Result",
    "WarningCode",
]
