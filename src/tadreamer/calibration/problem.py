"""The validated inputs every calibration method works on, and what a method hands back."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from tadreamer.calibration.correspondences import CorrespondenceFinder, MeasuredCloud, PairSet, subsample
from tadreamer.calibration.icp import IterationCallback
from tadreamer.calibration.options import CalibrationOptions
from tadreamer.calibration.result import Stage1Result
from tadreamer.calibration.seeds import Stream, generator
from tadreamer.calibration.settings import IcpSettings
from tadreamer.calibration_record import CalibrationWarning, WarningCode
from tadreamer.frames import FloatArray
from tadreamer.scaled_transform import ScaledTransform

__all__ = [
    "CalibrationMethod",
    "CalibrationProblem",
    "MethodOutcome",
    "axis_spread_warning",
]

AXES = "xyz"


@dataclass(eq=False)
class CalibrationProblem:
    """Imagined points (N, 3) and the prepared measured cloud, both in ``start``; hfovs in rad.

    ``first_frame`` (N,) marks the imagined points of the first frame (None when the cloud did
    not say). ``backward_targets`` is the measured subsample the backward correspondences query; it is
    drawn once from the seed so every stage and method sees the same one. ``rng`` feeds every
    ICP round's subsample and the global search (seeded, so a run is deterministic; the streams
    are in :mod:`tadreamer.calibration.seeds`).
    """

    imagined: FloatArray
    measured: MeasuredCloud
    image_hfov: float
    camera_hfov: float | None
    options: CalibrationOptions
    first_frame: NDArray[np.bool_] | None = None
    rng: np.random.Generator = field(init=False)
    backward_targets: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.rng = generator(self.options.seed, Stream.ROUNDS)
        keys = generator(self.options.seed, Stream.BACKWARD).random(len(self.measured))
        idx = subsample(np.arange(len(self.measured)), self.options.correspondences.points, keys)
        self.backward_targets = self.measured.points[idx]
        self._order: np.ndarray | None = None
        self._scores: dict[bytes, float] = {}

    def finder(self, transform: ScaledTransform) -> CorrespondenceFinder:
        """Correspondence sets cropped at ``transform``, drawn from one fixed seed (the same
        draw for every caller), at the full ICP sizes, with the range term when it is on."""
        rng = generator(self.options.seed, Stream.EVALUATION)
        settings = IcpSettings.full(self.options, ranges=True)
        return CorrespondenceFinder.for_round(
            self.imagined, transform, self.measured, settings, rng, self.backward_targets
        )

    def evaluate(self, transform: ScaledTransform, penalty: float = 0.0) -> float:
        """Trimmed objective (m², plus ``penalty``) of ``transform`` on sets drawn from one fixed
        seed, so that candidate maps from different starts are compared on equal terms. The data
        term is computed once per transform (stage 1 scores its starts, stage 2's safeguard again)."""
        key = np.concatenate([transform.scale, transform.rotation.ravel(), transform.translation]).tobytes()
        if key not in self._scores:
            pairs = self.finder(transform).find(transform)
            self._scores[key] = pairs.objective if len(pairs.weights) else math.inf
        return self._scores[key] + penalty

    def view_errors(self, transforms: Sequence[ScaledTransform]) -> FloatArray:
        """View errors (:mod:`tadreamer.calibration.view`) of candidate maps, compared with each
        other over every fit point: how the calibrated cloud's ranges along the sensor's rays
        disagree with the measured ones (relative, capped per ray; a ray one map leaves empty
        while another reaches it costs the cap; lower is better)."""
        assert self.measured.view is not None
        mapped = np.stack([t.apply(self.imagined) for t in transforms])
        return self.measured.view.errors(mapped)

    def measured_sample(self, count: int) -> FloatArray:
        """``count`` measured points for backward queries: the first ``count`` of
        ``backward_targets`` when it has that many, else a subsample of that size drawn from one
        fixed seed (the same for every caller)."""
        if count <= len(self.backward_targets):
            return self.backward_targets[:count]
        if count >= len(self.measured):
            return self.measured.points
        keys = generator(self.options.seed, Stream.MEASURED_SAMPLE).random(len(self.measured))
        return self.measured.points[subsample(np.arange(len(self.measured)), count, keys)]

    def imagined_sample(self, count: int) -> FloatArray:
        """The first ``count`` imagined points of one seeded random order (the same for every caller)."""
        if count >= len(self.imagined):
            return self.imagined
        if self._order is None:
            self._order = generator(self.options.seed, Stream.IMAGINED_ORDER).permutation(len(self.imagined))
        return self.imagined[self._order[:count]]

    @property
    def composite_bounds(self) -> tuple[FloatArray, FloatArray]:
        lo, hi = self.options.scales.bounds
        return np.full(3, lo), np.full(3, hi)


@dataclass(frozen=True, eq=False)
class MethodOutcome:
    """A method's map and bookkeeping; :func:`tadreamer.calibration.calibrate` adds quality figures."""

    transform: ScaledTransform
    stage1: Stage1Result
    stage2_scale: FloatArray
    iterations: int
    converged: bool
    warnings: tuple[CalibrationWarning, ...]
    stage1_s: float
    stage2_s: float
    pairs: PairSet | None = None


class CalibrationMethod(Protocol):
    """A calibration strategy selected by name (see :mod:`tadreamer.calibration.registry`)."""

    name: str
    summary: str

    def solve(self, problem: CalibrationProblem, callback: IterationCallback | None) -> MethodOutcome: ...


def axis_spread_warning(
    points: FloatArray, ratio: float, *, about_origin: bool
) -> tuple[np.ndarray, list[CalibrationWarning]]:
    """Axes along which ``points`` barely spread (a scale there is unobservable) and warnings.

    Spread is the RMS distance along the axis from the centroid (or from the origin when
    ``about_origin``, for scale-only fits). An axis is flagged when its spread is below
    ``ratio`` times the largest axis spread.
    """
    if len(points) < 3:
        return np.zeros(3, dtype=bool), []
    centred = points if about_origin else points - points.mean(axis=0)
    spread = np.sqrt(np.mean(centred**2, axis=0))
    top = float(spread.max())
    flagged = spread < ratio * top if top > 0 else np.ones(3, dtype=bool)
    warnings = [
        CalibrationWarning(
            WarningCode.UNOBSERVABLE_AXIS,
            f"the matched imagined points spread only {spread[k]:.3g} m along {AXES[k]} "
            f"(vs {top:.3g} m along {AXES[int(np.argmax(spread))]}); the scene is nearly planar there, "
            f"so the {AXES[k]} scale is poorly determined",
            axis=AXES[k],
        )
        for k in range(3)
        if flagged[k]
    ]
    return flagged, warnings


def elapsed(start: float, now: float) -> float:
    return max(0.0, now - start) if math.isfinite(start) else 0.0
