"""The calibration result: one frozen record with the map, its quality figures and warnings.

It lives in the core because it is an artifact shared by stages: the calibration stage makes it,
``tadreamer.io.calibration`` writes and reads its JSON file, the planner and the pipeline consume
it. :meth:`Calibration.to_dict` / :meth:`Calibration.from_dict` are its one dict form (the
calibration JSON contract minus the file's ``waypoints``). The records hold only plain values:
the options a result was computed with are their nested dict
(``tadreamer.calibration.CalibrationOptions.to_dict``).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame
from tadreamer.scaled_transform import ScaledTransform, rotation_angle
from tadreamer.types import PointCloud, Waypoints

__all__ = [
    "AXES",
    "MUST_NOT_USE",
    "Calibration",
    "CalibrationWarning",
    "KappaSource",
    "MapUncertainty",
    "Stage1Result",
    "WarningCode",
]

#: The ``start`` axes a scale is estimated along (x forward, y left, z up), as warnings name them.
AXES = ("x", "y", "z")
#: χ²₃ quantile at 95 %: a 3-D Gaussian lies within √(this · λ_max) of its mean with ≥ 95 %.
CHI2_3_95 = 7.814727903251178
#: Two-sided 95 % quantile of the standard normal.
Z_95 = 1.959963984540054


class KappaSource(str, Enum):
    """Where stage 1's planar axis ratio κ came from (the JSON holds the value string)."""

    CAMERA_HFOV = "camera-hfov"  # the real camera's hfov was given
    MEASURED_COVERAGE = "measured-coverage"  # Θ from the measured cloud's azimuth percentiles
    UNITY_FALLBACK = "unity-fallback"  # neither usable: κ = 1
    NOT_USED = "not-used"  # a method without stage 1


class WarningCode(str, Enum):
    """What a calibration warning is about; :attr:`must_not_use` says whether it voids the result."""

    TOO_FEW_POINTS = "too-few-points"
    IDENTITY_RETURNED = "identity-returned"
    KAPPA_FALLBACK = "kappa-fallback"
    SEARCH_AT_EDGE = "search-at-edge"
    UNOBSERVABLE_AXIS = "unobservable-axis"
    LOW_OVERLAP = "low-overlap"
    SCALE_AT_BOUND = "scale-at-bound"
    IMPLAUSIBLE_POSE = "implausible-pose"
    NO_COMMON_RAYS = "no-common-rays"

    @property
    def must_not_use(self) -> bool:
        """True when a result with this warning must not be used (a pipeline rejects the video):
        too few points, nothing estimated, the scale outside the search or at its bounds, too
        little overlap, a pose the shared first camera rules out, no common rays. The others
        (κ from the fallback, an axis kept at its stage-1 value) only qualify the result."""
        return self in MUST_NOT_USE


#: The codes that void a calibration (the one definition; the pipeline's feedback reads it).
MUST_NOT_USE = frozenset(
    {
        WarningCode.TOO_FEW_POINTS,
        WarningCode.IDENTITY_RETURNED,
        WarningCode.SEARCH_AT_EDGE,
        WarningCode.LOW_OVERLAP,
        WarningCode.SCALE_AT_BOUND,
        WarningCode.IMPLAUSIBLE_POSE,
        WarningCode.NO_COMMON_RAYS,
    }
)


@dataclass(frozen=True)
class CalibrationWarning:
    """A degenerate-input finding: its ``code``, a human ``message`` and, for an axis-specific
    code (``unobservable-axis``), the ``start`` ``axis`` it is about ("x", "y" or "z"), so that
    decisions read a field and never the wording. ``str()`` is the calibration JSON's form
    ``"code: message"``; :meth:`to_dict` the typed form (with the axis)."""

    code: WarningCode
    message: str
    axis: str | None = None

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "code", WarningCode(self.code))
        except ValueError:
            raise ValidationError(
                f"unknown calibration warning code {self.code!r}; expected one of: "
                + ", ".join(c.value for c in WarningCode)
            ) from None
        if self.axis is not None and self.axis not in AXES:
            raise ValidationError(f"a calibration warning's axis must be x, y or z, but got {self.axis!r}")

    def __str__(self) -> str:
        return f"{self.code.value}: {self.message}"

    @property
    def must_not_use(self) -> bool:
        return self.code.must_not_use

    @classmethod
    def parse(cls, text: str) -> CalibrationWarning:
        """Read back ``str(warning)``; raises ValidationError on an unknown code."""
        if not isinstance(text, str) or ": " not in text:
            raise ValidationError(f"a calibration warning must read 'code: message', but got {text!r}")
        code, message = text.split(": ", 1)
        return cls(code, message)  # type: ignore[arg-type]  # the code is checked in __post_init__

    def to_dict(self) -> dict[str, Any]:
        """``{"code", "message", "axis"}`` (axis null unless the code is about one)."""
        return {"code": self.code.value, "message": self.message, "axis": self.axis}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CalibrationWarning:
        """Read back :meth:`to_dict`; raises ValidationError on a missing key or unknown code."""
        try:
            axis = data.get("axis")
            return cls(data["code"], str(data["message"]), None if axis is None else str(axis))
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValidationError(f"a calibration warning needs 'code' and 'message' ({exc})") from None


def _warnings(items: Iterable[CalibrationWarning | str]) -> tuple[CalibrationWarning, ...]:
    return tuple(w if isinstance(w, CalibrationWarning) else CalibrationWarning.parse(w) for w in items)


@dataclass(frozen=True, eq=False)
class Stage1Result:
    """Stage 1's output S0 and how κ was obtained.

    ``kappa`` = s_y/s_x used by stage 1; ``kappa_source``: a :class:`KappaSource` (a string
    value is converted); ``theta`` (rad, NaN when unused) the Θ behind κ; ``scale`` (3,) S0;
    ``search_scale`` (3,) the best scale of the global search that started stage 1's ICP;
    ``rotation`` (3, 3) the fixed orientation stage 1 fitted S0 under: the identity (the paper's
    assumption) unless the clouds' dominant planes showed a tilt that explains them better (see
    :mod:`tadreamer.calibration.levelling`).
    """

    kappa: float
    kappa_source: KappaSource
    scale: FloatArray
    theta: float = math.nan
    search_scale: FloatArray = field(default_factory=lambda: np.ones(3))
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "kappa_source", KappaSource(self.kappa_source))
        except ValueError:
            raise ValidationError(
                f"unknown kappa_source {self.kappa_source!r}; expected one of: "
                + ", ".join(k.value for k in KappaSource)
            ) from None
        for name in ("scale", "search_scale"):
            arr = np.asarray(getattr(self, name), dtype=np.float64).reshape(3)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        R = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3).copy()
        R.setflags(write=False)
        object.__setattr__(self, "rotation", R)

    @classmethod
    def unused(cls) -> Stage1Result:
        return cls(1.0, KappaSource.NOT_USED, np.ones(3))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kappa": float(self.kappa),
            "kappa_source": self.kappa_source.value,
            "scale": [float(v) for v in self.scale],
            "theta_deg": None if math.isnan(self.theta) else math.degrees(self.theta),
            "search_scale": [float(v) for v in self.search_scale],
            "rotation": [[float(v) for v in row] for row in self.rotation],
        }


@dataclass(frozen=True, eq=False)
class MapUncertainty:
    """What a calibrated point's stated bound (``uncertainty_m``, a 95 % radius in m) comes from.

    Three independent parts, added in quadrature (:meth:`radius`):

    - the fit's own: ``covariance`` (9, 9) of (log s, rotation vector, t / ``length``) from a
      block jackknife over the final correspondences (:mod:`tadreamer.calibration.uncertainty`),
      propagated through the map's Jacobian at the point: √(χ²₃,₉₅ · λ_max(J·Σ·Jᵀ));
    - extrapolation: a point farther from the camera than the measured cloud reaches
      (``support_m``, the 95th percentile of the measured ranges) inherits the scale's
      uncertainty times its distance beyond it: z₉₅ · (σ_s(q) + ``beyond_support``) · (‖q‖ − support),
      σ_s(q) the log-scale 1σ along the point's direction (:meth:`axis_sigma`);
    - the imagined route's own error, which no calibration removes (pose drift of the
      reconstruction): ``route_drift`` × ‖q‖ (a 95 % radius per metre from camera 0).
    """

    covariance: FloatArray
    length: float
    support_m: float
    beyond_support: float = 0.0
    route_drift: float = 0.0

    def __post_init__(self) -> None:
        C = np.asarray(self.covariance, dtype=np.float64).reshape(9, 9)
        if not np.all(np.isfinite(C)):
            raise ValidationError("uncertainty covariance must be 9×9 finite values")
        C = 0.5 * (C + C.T)
        C.setflags(write=False)
        object.__setattr__(self, "covariance", C)
        for name in ("length", "support_m", "beyond_support", "route_drift"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise ValidationError(f"uncertainty {name} must be a finite number >= 0, but got {v}")
            object.__setattr__(self, name, v)

    @property
    def scale_sigma(self) -> float:
        """The largest 1σ of a log-scale (relative scale uncertainty) in the covariance."""
        return float(math.sqrt(max(float(np.linalg.eigvalsh(self.covariance[:3, :3])[-1]), 0.0)))

    def axis_sigma(self, directions: ArrayLike) -> FloatArray:
        """(N,) relative 1σ of the scale along each direction (N, 3): √(uᵀ·Σ_log s·u) with u the
        unit direction's absolute components (a z-scale known poorly barely moves a level route)."""
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        u = np.abs(d) / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        return np.sqrt(np.clip(np.einsum("ni,ij,nj->n", u, self.covariance[:3, :3], u), 0.0, None))

    def radius(self, transform: ScaledTransform, points: ArrayLike) -> FloatArray:
        """(N,) 95 % radius (m) of the calibrated positions of imagined ``start`` points (N, 3)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        J = transform.jacobian(p, max(self.length, 1e-12))
        cov = np.einsum("nij,jk,nlk->nil", J, self.covariance, J)
        fit = CHI2_3_95 * np.clip(np.linalg.eigvalsh(cov)[:, -1], 0.0, None)
        q = transform.apply(p)
        distance = np.linalg.norm(q, axis=1)
        outside = np.maximum(distance - self.support_m, 0.0)
        beyond = Z_95 * (self.axis_sigma(q) + self.beyond_support) * outside
        route = self.route_drift * distance
        return np.sqrt(fit + beyond**2 + route**2)

    def to_dict(self) -> dict[str, Any]:
        return {
            "parameters": "log scale (3), rotation vector (3), translation / length (3)",
            "covariance": [[float(v) for v in row] for row in self.covariance],
            "length": self.length,
            "support_m": self.support_m,
            "beyond_support": self.beyond_support,
            "route_drift": self.route_drift,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MapUncertainty:
        if not isinstance(data, Mapping):
            raise ValidationError(f"'uncertainty' must be an object, but got {data!r}")
        try:
            return cls(
                data["covariance"],
                float(data["length"]),
                float(data["support_m"]),
                float(data.get("beyond_support", 0.0)),
                float(data.get("route_drift", 0.0)),
            )
        except KeyError as exc:
            raise ValidationError(f"'uncertainty' lacks the key {exc.args[0]!r}") from None


@dataclass(frozen=True, eq=False)
class Calibration:
    """Map from imagined ``start`` points to the measured cloud's metric ``start`` frame.

    ``q = R · diag(scale) · p + t`` with ``scale`` (3,) the composite S* = S1·S0 along the
    ``start`` axes (x forward, y left, z up), ``rotation`` (3, 3) and ``translation`` (3,) in m.

    Quality figures, defined once:

    - ``rmse`` (m, lower is better): trimmed RMS correspondence distance at the final map,
      √(½·(trimmed forward MSE + trimmed backward MSE)), over the sensor-visible imagined
      subsample and the measured subsample, with the trimming fractions of the options.
    - ``overlap`` (0–1, higher is better): fraction of the measured subsample whose nearest
      calibrated imagined point lies within ``inlier_distance`` m.
    - ``iterations``: estimator updates over all ICP stages and rounds; ``converged``: the
      last ICP round met its criteria (True for methods without ICP).

    ``warnings`` hold degenerate-input findings (:class:`CalibrationWarning`: a
    :class:`WarningCode` and a message; strings "code: message" are converted);
    :attr:`must_not_use` is True when one of their codes voids the result (a pipeline rejects
    the video on it). ``uncertainty``: what each calibrated point's 95 % radius comes from
    (:class:`MapUncertainty`; None when not estimated, e.g. a file from before issue 21), which
    :meth:`apply_waypoints` states as ``uncertainty_m``; not voiding by itself.
    ``timing`` has ``stage1_s``, ``stage2_s``, ``total_s`` (seconds).
    ``options``: the settings the result was computed with, as the nested dict of
    ``CalibrationOptions.to_dict()`` (empty when unknown); ``seed``: the seed (None when unknown).
    """

    method: str
    scale: FloatArray
    rotation: FloatArray
    translation: FloatArray
    stage1: Stage1Result
    rmse: float
    overlap: float
    iterations: int
    converged: bool
    warnings: tuple[CalibrationWarning, ...] = ()
    timing: Mapping[str, float] = field(default_factory=dict)
    stage2_scale: FloatArray = field(default_factory=lambda: np.ones(3))
    inlier_distance: float = math.nan
    options: Mapping[str, Any] = field(default_factory=dict)
    seed: int | None = None
    uncertainty: MapUncertainty | None = None

    def __post_init__(self) -> None:
        transform = ScaledTransform(self.scale, self.rotation, self.translation)
        object.__setattr__(self, "scale", transform.scale)
        object.__setattr__(self, "rotation", transform.rotation)
        object.__setattr__(self, "translation", transform.translation)
        s1 = np.asarray(self.stage2_scale, dtype=np.float64).reshape(3)
        s1.setflags(write=False)
        object.__setattr__(self, "stage2_scale", s1)
        object.__setattr__(self, "warnings", _warnings(self.warnings))
        object.__setattr__(self, "options", MappingProxyType(copy.deepcopy(dict(self.options))))
        if self.seed is not None:
            object.__setattr__(self, "seed", int(self.seed))
        timing = {k: float(self.timing.get(k, 0.0)) for k in ("stage1_s", "stage2_s", "total_s")}
        timing.update({k: float(v) for k, v in self.timing.items()})
        object.__setattr__(self, "timing", MappingProxyType(timing))

    @property
    def transform(self) -> ScaledTransform:
        return ScaledTransform(self.scale, self.rotation, self.translation)

    @property
    def must_not_use(self) -> bool:
        """True when a warning's code says the result must not be used (see :class:`WarningCode`)."""
        return any(w.must_not_use for w in self.warnings)

    @property
    def kappa(self) -> float:
        """The final planar axis ratio s_y/s_x of the composite scale."""
        return float(self.scale[1] / self.scale[0])

    def apply_points(self, points: ArrayLike) -> FloatArray:
        """(N, 3) imagined ``start`` points → (N, 3) metric ``start`` points."""
        return self.transform.apply(points)

    def apply_cloud(self, cloud: PointCloud) -> PointCloud:
        """Calibrated copy of an imagined ``start`` cloud; normals follow (R·S⁻¹·n, renormalised)."""
        _require_start(cloud.frame, "cloud")
        attrs = dict(cloud.attributes)
        if "normal" in attrs:
            n = (np.asarray(attrs["normal"], dtype=np.float64) / self.scale) @ self.rotation.T
            attrs["normal"] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        return PointCloud(self.apply_points(cloud.points), attrs, Frame.START)

    def waypoint_uncertainty(self, points: ArrayLike) -> FloatArray:
        """(N,) stated 95 % radius (m) of the calibrated positions of imagined points; NaN when
        this result carries no :class:`MapUncertainty`."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self.uncertainty is None:
            return np.full(len(p), np.nan)
        return self.uncertainty.radius(self.transform, p)

    def apply_waypoints(self, waypoints: Waypoints) -> Waypoints:
        """w = R·S*·ŵ + t; modes and times unchanged, yaw follows the mapped heading direction;
        each waypoint states its bound ``uncertainty_m`` (:meth:`waypoint_uncertainty`) when the
        result has one."""
        _require_start(waypoints.frame, "waypoints")
        yaws = waypoints.yaws
        heading = np.stack([np.cos(yaws), np.sin(yaws), np.zeros_like(yaws)], axis=1)
        mapped = self.transform.apply_directions(np.nan_to_num(heading))
        new_yaw = np.where(np.isnan(yaws), np.nan, np.arctan2(mapped[:, 1], mapped[:, 0]))
        bounds = self.waypoint_uncertainty(waypoints.positions)
        return waypoints.with_positions(self.apply_points(waypoints.positions), Frame.START, new_yaw, bounds)

    def to_dict(self) -> dict[str, Any]:
        """The calibration JSON contract (``tadreamer calibrate --out``; the file adds ``waypoints``,
        see :mod:`tadreamer.io.calibration`)."""
        return {
            "method": self.method,
            "frame": Frame.START.value,
            "mapping": "q = R * diag(scale) * p + t",
            "scale": [float(v) for v in self.scale],
            "rotation": [[float(v) for v in row] for row in self.rotation],
            "translation": [float(v) for v in self.translation],
            "stage1": self.stage1.to_dict(),
            "stage2": {"scale": [float(v) for v in self.stage2_scale]},
            "rmse": _finite_or_none(self.rmse),
            "overlap": _finite_or_none(self.overlap),
            "inlier_distance": _finite_or_none(self.inlier_distance),
            "iterations": int(self.iterations),
            "converged": bool(self.converged),
            "warnings": [str(w) for w in self.warnings],
            "timing": {k: float(v) for k, v in self.timing.items()},
            "options": copy.deepcopy(dict(self.options)),
            "seed": self.seed,
            "uncertainty": None if self.uncertainty is None else self.uncertainty.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Calibration:
        """Read back :meth:`to_dict`'s output; raises ValidationError naming a missing key."""
        try:
            s1 = data["stage1"]
            stage1 = Stage1Result(
                float(s1["kappa"]),
                str(s1["kappa_source"]),
                s1["scale"],
                math.nan if s1.get("theta_deg") is None else math.radians(float(s1["theta_deg"])),
                s1.get("search_scale", s1["scale"]),
                s1.get("rotation", np.eye(3).tolist()),
            )
            return cls(
                method=str(data["method"]),
                scale=data["scale"],
                rotation=data["rotation"],
                translation=data["translation"],
                stage1=stage1,
                rmse=math.nan if data["rmse"] is None else float(data["rmse"]),
                overlap=math.nan if data["overlap"] is None else float(data["overlap"]),
                iterations=int(data["iterations"]),
                converged=bool(data["converged"]),
                warnings=tuple(CalibrationWarning.parse(w) for w in data["warnings"]),
                timing=dict(data["timing"]),
                stage2_scale=data.get("stage2", {}).get("scale", [1.0, 1.0, 1.0]),
                inlier_distance=math.nan
                if data.get("inlier_distance") is None
                else float(data["inlier_distance"]),
                options=_options_of(data.get("options", {})),
                seed=None if data.get("seed") is None else _integer(data["seed"], "seed"),
                uncertainty=None
                if data.get("uncertainty") is None
                else MapUncertainty.from_dict(data["uncertainty"]),
            )
        except KeyError as exc:
            raise ValidationError(f"calibration data lacks the key {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise ValidationError(f"calibration data is malformed: {exc}") from None

    def __repr__(self) -> str:
        angle = math.degrees(rotation_angle(self.rotation))
        return (
            f"Calibration(method={self.method}, scale={np.round(self.scale, 4).tolist()}, "
            f"rotation={angle:.2f}°, translation={np.round(self.translation, 3).tolist()} m, "
            f"rmse={self.rmse:.4f} m, overlap={self.overlap:.2f}, iterations={self.iterations}, "
            f"converged={self.converged}, warnings={len(self.warnings)})"
        )


def _require_start(frame: Frame, what: str) -> None:
    if frame is not Frame.START:
        raise ValidationError(f"imagined {what} must be in the 'start' frame, but are in {frame}")


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _options_of(value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ValidationError(f"'options' must be an object, but got {value!r}")
    return dict(value)


def _integer(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValidationError(f"'{name}' must be an integer, but got {value!r}")
    return value
