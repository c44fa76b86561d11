"""Tunable settings of the calibration: a few nested frozen records with tested defaults.

:class:`CalibrationOptions` groups them by the part of the solver that reads them:
``scales`` (bounds), ``search`` (stage 1's global scale search), ``levelling`` (stage 1's
tilt), ``correspondences`` (sample sizes, trimming, range weights, the sensor window), ``icp``
(rounds, acceleration, :class:`ConvergenceCriteria`), ``stage2`` (multi-start, screening, final
refinement, pose prior, observability), ``warnings`` (quality thresholds) and ``uncertainty``
(the bound stated on every calibrated point); plus a few
top-level fields. Every field carries its help text (``field(metadata={"help": …})``), which
:func:`options_toml` prints as comments; every field is read by the solver.

The same nesting is the TOML file of ``tadreamer calibrate --options`` (one table per record,
``[icp.criteria]`` for the criteria) and the ``options`` object of the calibration JSON
(:meth:`CalibrationOptions.to_dict` / :meth:`CalibrationOptions.from_dict`; unknown keys are an
error naming the key).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, get_type_hints

from tadreamer.errors import ConfigError, ValidationError
from tadreamer.io.tomlfile import read_toml
from tadreamer.schema import SettingError, unknown_key

__all__ = [
    "CalibrationOptions",
    "ConvergenceCriteria",
    "CorrespondenceOptions",
    "IcpOptions",
    "LevellingOptions",
    "ScaleOptions",
    "SearchOptions",
    "Stage2Options",
    "UncertaintyOptions",
    "WarningOptions",
    "load_options",
    "options_from_table",
    "options_toml",
]


#: Estimators of stage 2's final refinement (``stage2.refiner``).
REFINERS = ("gauss-newton", "block")
#: How stage 2 chooses among candidate maps (``stage2.select``).
SELECTIONS = ("view", "objective")


def _opt(default: Any, help: str) -> Any:
    """A field with a default and its help text."""
    return field(default=default, metadata={"help": help})


class _Record:
    """Shared validation and dict round trip of the option records."""

    SECTION: ClassVar[str] = ""

    def _name(self, name: str) -> str:
        return f"{self.SECTION}.{name}" if self.SECTION else name

    def _integers(self, minimums: Mapping[str, int]) -> None:
        for name, minimum in minimums.items():
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
                raise SettingError(self._name(name), f"must be an integer >= {minimum}, but got {value!r}")

    def _numbers(self, names: tuple[str, ...]) -> None:
        for name in names:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise SettingError(self._name(name), f"must be a number, but got {value!r}")
            object.__setattr__(self, name, float(value))

    def _within(self, name: str, low: float, high: float, *, closed_low: bool, closed_high: bool) -> None:
        value = getattr(self, name)
        ok_low = value >= low if closed_low else value > low
        ok_high = value <= high if closed_high else value < high
        if not (math.isfinite(value) and ok_low and ok_high):
            span = f"{'[' if closed_low else '('}{low:g}, {high:g}{']' if closed_high else ')'}"
            raise SettingError(self._name(name), f"must be in {span}, but got {value!r}")

    def _interval(self, name: str) -> None:
        value = getattr(self, name)
        try:
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise SettingError(self._name(name), f"must be (low, high), but got {value!r}") from None
        if not (0 < lo < hi and math.isfinite(hi)):
            problem = f"must be (low, high) with 0 < low < high, but got {(lo, hi)}"
            raise SettingError(self._name(name), problem)
        object.__setattr__(self, name, (lo, hi))

    def to_dict(self) -> dict[str, Any]:
        """Plain nested values (tuples as lists), for the calibration JSON and TOML files."""
        out: dict[str, Any] = {}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if isinstance(value, _Record):
                value = value.to_dict()
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Any:
        """The record from :meth:`to_dict`'s form; missing keys keep their defaults.

        Unknown keys and wrong types raise :class:`~tadreamer.schema.SettingError` (a
        ValidationError) naming the dotted key."""
        prefix = f"{cls.SECTION}." if cls.SECTION else ""
        if not isinstance(data, Mapping):
            raise SettingError(cls.SECTION, f"must be a table of settings, but got {data!r}")
        known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
        unknown = [k for k in data if k not in known]
        if unknown:
            raise unknown_key(f"{prefix}{unknown[0]}", known)
        hints = get_type_hints(cls)
        values: dict[str, Any] = {}
        for name, value in data.items():
            kind = hints[name]
            if isinstance(kind, type) and issubclass(kind, _Record):
                values[name] = kind.from_dict(value)
            elif isinstance(value, list):
                values[name] = tuple(value)
            else:
                values[name] = value
        return cls(**values)


@dataclass(frozen=True)
class ConvergenceCriteria(_Record):
    """When one trimmed-ICP round stops (whichever comes first)."""

    SECTION: ClassVar[str] = "icp.criteria"

    max_iterations: int = _opt(60, "estimator updates per round (the round ends unconverged after this)")
    relative_objective: float = _opt(
        1e-5, "converged when the trimmed objective falls by less than this fraction of its previous value"
    )
    parameter_change: float = _opt(
        1e-5, "converged when the largest step max(|Δ log s|, turn in rad, |Δt| / cloud extent) is below this"
    )

    def __post_init__(self) -> None:
        self._integers({"max_iterations": 1})
        self._numbers(("relative_objective", "parameter_change"))
        for name in ("relative_objective", "parameter_change"):
            self._within(name, 0.0, math.inf, closed_low=True, closed_high=False)


@dataclass(frozen=True)
class ScaleOptions(_Record):
    """Bounds on the scales."""

    SECTION: ClassVar[str] = "scales"

    bounds: tuple[float, float] = _opt(
        (0.02, 50.0), ("every composite per-axis scale stays inside (low, high)")
    )
    stage2_bounds: tuple[float, float] = _opt(
        (0.5, 2.0), "stage 2 may change the stage-1 scale by a factor inside (low, high) only (contains 1)"
    )

    def __post_init__(self) -> None:
        self._interval("bounds")
        self._interval("stage2_bounds")
        lo, hi = self.stage2_bounds
        if not lo <= 1.0 <= hi:
            raise ValidationError(f"scales.stage2_bounds must contain 1.0, but got {(lo, hi)}")


@dataclass(frozen=True)
class SearchOptions(_Record):
    """Stage 1's (and the isotropic baseline's) global coarse-to-fine scale search, before any ICP."""

    SECTION: ClassVar[str] = "search"

    scale_range: tuple[float, float] = _opt(
        (0.1, 10.0), "interval of scales the search covers (a warning when the best lies on its edge)"
    )
    grid: int = _opt(9, "log-spaced values per free axis and level")
    levels: int = _opt(3, "levels; each finer one is centred on the previous level's best cell")
    points: int = _opt(500, "forward and backward points the candidates are scored on")
    basins: int = _opt(1, "local minima of the coarse grid refined and handed to stage 2 (1: the deepest)")
    score: str = _opt(
        "objective",
        "what ranks the candidates: 'objective' (the trimmed ICP objective) or 'view' (ranges along the "
        "sensor's rays, calibration/view.py; measured worse on Table II's waypoints, docs/calibration.md)",
    )

    def __post_init__(self) -> None:
        self._interval("scale_range")
        self._integers({"grid": 3, "levels": 1, "points": 10, "basins": 1})
        if self.score not in SELECTIONS:
            names = ", ".join(SELECTIONS)
            raise ValidationError(f"search.score must be one of {names}, but got {self.score!r}")


@dataclass(frozen=True)
class LevellingOptions(_Record):
    """Stage 1's tilt from the clouds' dominant planes (see calibration/levelling.py)."""

    SECTION: ClassVar[str] = "levelling"

    enabled: bool = _opt(True, "also fit under the rotation that levels the imagined dominant plane")
    max_deg: float = _opt(40.0, "the imagined plane's normal lies within this of the measured one (°)")
    min_deg: float = _opt(0.5, "a tilt below this (°) is not worth a second fit")
    turns_deg: tuple[float, ...] = _opt(
        (0.0,), "turns about the plane normal (°) tried with the levelling rotation (it cannot see them)"
    )

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValidationError(f"levelling.enabled must be true or false, but got {self.enabled!r}")
        self._numbers(("max_deg", "min_deg"))
        self._within("max_deg", 0.0, 90.0, closed_low=False, closed_high=True)
        self._within("min_deg", 0.0, 90.0, closed_low=True, closed_high=True)
        try:
            turns = tuple(float(v) for v in self.turns_deg)
        except (TypeError, ValueError):
            raise ValidationError(
                f"levelling.turns_deg must be a list of angles, but got {self.turns_deg!r}"
            ) from None
        if not turns or not all(math.isfinite(t) for t in turns):
            raise ValidationError(
                f"levelling.turns_deg must be a non-empty list of angles, but got {turns!r}"
            )
        object.__setattr__(self, "turns_deg", turns)


@dataclass(frozen=True)
class CorrespondenceOptions(_Record):
    """Which pairs an ICP step sees: sample sizes, trimming, range weights, the sensor window."""

    SECTION: ClassVar[str] = "correspondences"

    points: int = _opt(
        3000,
        (
            "forward pairs (imagined points the sensor could see) and "
            "backward pairs (measured points) per round"
        ),
    )
    tree_points: int = _opt(12000, "imagined points inside the window that the backward queries search")
    trim_forward: float = _opt(0.6, "fraction of the forward pairs kept (the closest, by weighted distance)")
    trim_backward: float = _opt(0.8, "fraction of the backward pairs kept")
    range_exponent: float = _opt(
        2.0,
        "residuals weighted by (ℓ / r)^γ, r the measured range, ℓ its median: 2 compares relative errors "
        "(ToF and imagination errors grow with range), 0 absolute distances",
    )
    range_term: float = _opt(
        0.0,
        "weight of the range-along-the-ray term (point-to-plane distance / cos incidence: a ToF pixel's "
        "depth error) in stage 2's refinement and in the scores; 0: point-to-point only",
    )
    grazing_cos: float = _opt(
        0.2, "floor of cos(incidence) in the range term (a ground seen at 5° would weigh 130×)"
    )
    ray_resolution_deg: float = _opt(1.0, "cell size (°) of the sensor window's ray grid")
    window_dilation: int = _opt(1, "cells the window's angular extent is dilated by (not its range limit)")
    range_margin: float = _opt(
        0.0,
        (
            "an imagined point is visible up to reach·(1 + this) + "
            "range_margin_m (a margin biases the scale low)"
        ),
    )
    range_margin_m: float = _opt(0.0, "absolute range margin (m), see range_margin")

    def __post_init__(self) -> None:
        self._integers({"points": 10, "tree_points": 10, "window_dilation": 0})
        self._numbers(
            (
                "trim_forward",
                "trim_backward",
                "range_exponent",
                "range_term",
                "grazing_cos",
                "ray_resolution_deg",
                "range_margin",
                "range_margin_m",
            )
        )
        for name in ("trim_forward", "trim_backward"):
            self._within(name, 0.0, 1.0, closed_low=False, closed_high=True)
        self._within("range_exponent", 0.0, 4.0, closed_low=True, closed_high=True)
        self._within("range_term", 0.0, math.inf, closed_low=True, closed_high=False)
        self._within("grazing_cos", 0.0, 1.0, closed_low=False, closed_high=True)
        self._within("ray_resolution_deg", 0.0, 30.0, closed_low=False, closed_high=True)
        for name in ("range_margin", "range_margin_m"):
            self._within(name, 0.0, math.inf, closed_low=True, closed_high=False)


@dataclass(frozen=True)
class IcpOptions(_Record):
    """The trimmed ICP loop every estimator runs in."""

    SECTION: ClassVar[str] = "icp"

    rounds: int = _opt(2, "rounds of a full-size ICP; each re-crops and re-samples at the current map")
    anderson_depth: int = _opt(
        0,
        "past steps of safeguarded Anderson acceleration (0: plain ICP; Anderson's extrapolation amplifies "
        "last-bit rounding, so its results move with the CPU)",
    )
    criteria: ConvergenceCriteria = field(
        default_factory=ConvergenceCriteria, metadata={"help": ("when one round stops")}
    )

    def __post_init__(self) -> None:
        self._integers({"rounds": 1, "anderson_depth": 0})
        if not isinstance(self.criteria, ConvergenceCriteria):
            raise ValidationError(
                f"icp.criteria must be a ConvergenceCriteria, but got {type(self.criteria).__name__}"
            )


@dataclass(frozen=True)
class Stage2Options(_Record):
    """Stage 2: multi-start, screening, final refinement, pose prior, observability."""

    SECTION: ClassVar[str] = "stage2"

    refine_points: int = _opt(
        3000,
        (
            "points per direction of the final refinement (4× in its "
            "backward tree); 6000 is more accurate, slower"
        ),
    )
    hypothesis_grid: int = _opt(
        5, ("the first start's grid of factors per axis group (1: start from stage 1 alone)")
    )
    hypothesis_range: float = _opt(1.5, "factors of the hypotheses span [1/this, this]")
    hypothesis_points: int = _opt(300, "points per direction of one hypothesis' short similarity ICP")
    hypothesis_iterations: int = _opt(6, "estimator updates of one hypothesis")
    hypothesis_keep: int = _opt(3, "distinct best hypotheses that are screened")
    alternative_grid: int = _opt(3, "grid of factors per axis group around each alternative stage-1 start")
    screen_points: int = _opt(
        500, ("points per direction of the screening runs (and of stage 1 when stage 2 follows)")
    )
    screen_iterations: int = _opt(10, "estimator updates per screening run")
    pose_prior: float = _opt(0.0, "weight λ_t of λ_t·‖t‖² (the first frames share the camera); 0: off")
    rotation_prior: float = _opt(0.0, "weight λ of λ·ℓ²·(3 − tr R), ℓ the measured median range; 0: off")
    observability_ratio: float = _opt(
        0.15,
        (
            "an axis the visible imagined points spread along by less than "
            "this × the largest keeps its stage-1 scale"
        ),
    )
    information_ratio: float = _opt(
        0.015, "an axis along an information eigenvalue below this × the median keeps its stage-1 scale"
    )
    select: str = _opt(
        "objective",
        "how the screened basins, the refined map and the starts are chosen among: 'objective' (the trimmed "
        "ICP objective) or 'view' (the lowest view error: ranges along the sensor's rays, "
        "calibration/view.py; lower MADE, worse waypoints on Table II, docs/calibration.md)",
    )
    first_frame_refinement: bool = _opt(
        False,
        "also refine the result on the first imagined frame's points alone (a 'frame' attribute) and keep "
        "whichever map scores lower (stage2.select): fits frame 0's depth, not the route",
    )
    refiner: str = _opt(
        "block",
        "estimator of the final refinement: 'block' (alternating Kabsch and per-axis line fits, point-to-"
        "point only) or 'gauss-newton' (Levenberg-Marquardt on the point-to-point and range terms)",
    )

    def __post_init__(self) -> None:
        self._integers(
            {
                "refine_points": 10,
                "hypothesis_grid": 1,
                "hypothesis_points": 10,
                "hypothesis_iterations": 1,
                "hypothesis_keep": 1,
                "alternative_grid": 1,
                "screen_points": 10,
                "screen_iterations": 1,
            }
        )
        self._numbers(
            ("hypothesis_range", "pose_prior", "rotation_prior", "observability_ratio", "information_ratio")
        )
        self._within("hypothesis_range", 1.0, math.inf, closed_low=True, closed_high=False)
        for name in ("pose_prior", "rotation_prior"):
            self._within(name, 0.0, math.inf, closed_low=True, closed_high=False)
        for name in ("observability_ratio", "information_ratio"):
            self._within(name, 0.0, 1.0, closed_low=True, closed_high=False)
        if self.select not in SELECTIONS:
            raise ValidationError(
                f"stage2.select must be one of {', '.join(SELECTIONS)}, but got {self.select!r}"
            )
        if not isinstance(self.first_frame_refinement, bool):
            value = self.first_frame_refinement
            raise ValidationError(f"stage2.first_frame_refinement must be true or false, but got {value!r}")
        if self.refiner not in REFINERS:
            raise ValidationError(
                f"stage2.refiner must be one of {', '.join(REFINERS)}, but got {self.refiner!r}"
            )


@dataclass(frozen=True)
class WarningOptions(_Record):
    """Quality thresholds: past them the result carries a warning."""

    SECTION: ClassVar[str] = "warnings"

    min_points: int = _opt(100, "too-few-points below this many points in either cloud")
    min_overlap: float = _opt(
        0.3, ("low-overlap below this fraction of measured points near the calibrated cloud")
    )
    inlier_distance: float | None = _opt(
        None,
        (
            "distance (m) that counts as overlap; unset: 3 × the measured "
            "point spacing, at least 2 % of its median range"
        ),
    )
    stage1_observability_ratio: float = _opt(
        0.05, "unobservable-axis in stage 1 for an axis spread below this × the largest, about the origin"
    )
    plausible_translation: float = _opt(
        0.3, "implausible-pose when the map moves the cloud farther than this × the measured median range"
    )
    plausible_rotation_deg: float = _opt(
        20.0, ("implausible-pose when the map turns the cloud by more than this (°)")
    )

    def __post_init__(self) -> None:
        self._integers({"min_points": 1})
        self._numbers(
            ("min_overlap", ("stage1_observability_ratio"), "plausible_translation", "plausible_rotation_deg")
        )
        self._within("min_overlap", 0.0, 1.0, closed_low=True, closed_high=True)
        self._within("stage1_observability_ratio", 0.0, 1.0, closed_low=True, closed_high=False)
        self._within("plausible_translation", 0.0, math.inf, closed_low=False, closed_high=False)
        self._within("plausible_rotation_deg", 0.0, 180.0, closed_low=False, closed_high=True)
        if self.inlier_distance is not None:
            self._numbers(("inlier_distance",))
            self._within("inlier_distance", 0.0, math.inf, closed_low=False, closed_high=False)


@dataclass(frozen=True)
class UncertaintyOptions(_Record):
    """The stated bound on every calibrated point (``uncertainty_m``, a 95 % radius; issue 21)."""

    SECTION: ClassVar[str] = "uncertainty"

    blocks: int = _opt(
        3, "jackknife blocks per direction (azimuth, elevation, range) of the measured pairs: blocks³ in all"
    )
    beyond_support: float = _opt(
        0.02,
        "relative scale uncertainty (1σ) added to the fit's beyond the measured cloud's reach: the "
        "imagination's depth warp is not linear, so the scale fitted on what was measured drifts past it",
    )
    route_drift: float = _opt(
        0.10,
        "the imagined route's own error no calibration removes (the reconstruction's pose drift and how far "
        "its route's scale strays from its depth's), as a 95 % radius per metre from the first camera; "
        "0 states the map's uncertainty alone",
    )

    weak_axis_sigma: float = _opt(
        0.35,
        "log-scale 1σ added for a scale axis the method could not observe (unobservable-axis: kept at its "
        "stage-1 value, which nothing measured checks), along the valley that keeps the matched points put; "
        "0.35 ≈ stage 2's factor bounds [0.5, 2] as ±2σ",
    )

    def __post_init__(self) -> None:
        self._integers({"blocks": 2})
        self._numbers(("beyond_support", "route_drift", "weak_axis_sigma"))
        self._within("weak_axis_sigma", 0.0, math.inf, closed_low=True, closed_high=False)
        self._within("beyond_support", 0.0, math.inf, closed_low=True, closed_high=False)
        self._within("route_drift", 0.0, math.inf, closed_low=True, closed_high=False)


@dataclass(frozen=True)
class CalibrationOptions(_Record):
    """Settings shared by every calibration method; each group is its own record."""

    scales: ScaleOptions = field(default_factory=ScaleOptions, metadata={"help": "bounds on the scales"})
    search: SearchOptions = field(
        default_factory=SearchOptions, metadata={"help": ("stage 1's global scale search")}
    )
    levelling: LevellingOptions = field(
        default_factory=LevellingOptions, metadata={"help": ("stage 1's tilt from the dominant planes")}
    )
    correspondences: CorrespondenceOptions = field(
        default_factory=CorrespondenceOptions, metadata={"help": ("pairs, trimming, range weights, window")}
    )
    icp: IcpOptions = field(default_factory=IcpOptions, metadata={"help": "the trimmed ICP loop"})
    stage2: Stage2Options = field(
        default_factory=Stage2Options, metadata={"help": ("stage 2's multi-start, screening and refinement")}
    )
    warnings: WarningOptions = field(
        default_factory=WarningOptions, metadata={"help": ("quality thresholds of the warnings")}
    )
    uncertainty: UncertaintyOptions = field(
        default_factory=UncertaintyOptions, metadata={"help": "the 95 % bound on every calibrated point"}
    )
    coverage_percentile: float = _opt(
        1.0, "azimuth percentile (each side) of the measured horizontal coverage Θ behind κ"
    )
    median_resolution_deg: float = _opt(0.5, "ray-grid cell size (°) of the global-median baseline")
    max_imagined_points: int = _opt(
        60000,
        (
            "at most this many imagined points (a seeded subsample) "
            "take part in the fit; the map applies to all"
        ),
    )
    first_frame_share: float = _opt(
        0.0,
        "share of the fit sample taken from the first imagined frame's points (an imagined cloud with a "
        "'frame' attribute): frame 0 shares the sensor's viewpoint; 0: a uniform sample",
    )
    seed: int = _opt(0, "every random subsample derives from this seed, so results are deterministic")

    def __post_init__(self) -> None:
        for f in fields(self):
            kind = get_type_hints(type(self))[f.name]
            value = getattr(self, f.name)
            if isinstance(kind, type) and issubclass(kind, _Record) and not isinstance(value, kind):
                raise ValidationError(f"{f.name} must be a {kind.__name__}, but got {type(value).__name__}")
        self._integers({"max_imagined_points": 100, "seed": 0})
        self._numbers(("coverage_percentile", "median_resolution_deg", "first_frame_share"))
        self._within("first_frame_share", 0.0, 1.0, closed_low=True, closed_high=True)
        self._within("coverage_percentile", 0.0, 25.0, closed_low=True, closed_high=False)
        self._within("median_resolution_deg", 0.0, 30.0, closed_low=False, closed_high=True)


def load_options(path: str | Path) -> CalibrationOptions:
    """Read a ``tadreamer calibrate --options`` TOML file (settings left out keep their defaults).
    Errors name the file and the key."""
    p = Path(path)
    data = read_toml(p, "file", lambda path, problem: ConfigError(f"{path}: {problem}"))
    return options_from_table(data, file=p)


def options_from_table(table: Any, prefix: str = "", file: str | Path | None = None) -> CalibrationOptions:
    """:meth:`CalibrationOptions.from_dict` for a TOML table found at ``prefix`` (a run config's
    ``calibrate.options``) in ``file``: every error is one :class:`SettingError` naming both."""
    try:
        options = CalibrationOptions.from_dict(table)
    except SettingError as exc:
        raise (exc.under(prefix) if prefix else exc).at(file) from None
    except (ValidationError, TypeError) as exc:  # a cross-field check: its message names the key
        raise SettingError(prefix, str(exc), file) from None
    return options


def options_toml(options: CalibrationOptions | None = None) -> str:
    """``options`` (the defaults when None) as the TOML file ``tadreamer calibrate --options``
    reads: one table per record, each setting preceded by its help text."""
    options = options or CalibrationOptions()
    lines = ["# tadreamer calibrate --options: every setting, with its default; delete what you keep.", ""]
    nested: list[tuple[str, _Record]] = []
    for f in fields(options):
        value = getattr(options, f.name)
        if isinstance(value, _Record):
            nested.append((f.name, value))
        else:
            lines += _toml_setting(f, value)
    for name, record in nested:
        _toml_table(name, record, lines)
    return "\n".join(lines).rstrip() + "\n"


def _toml_table(name: str, record: _Record, lines: list[str]) -> None:
    title = (type(record).__doc__ or "").splitlines()[0]
    lines += ["", f"[{name}]  # {title}"]
    inner: list[tuple[str, _Record]] = []
    for f in fields(record):  # type: ignore[arg-type]
        value = getattr(record, f.name)
        if isinstance(value, _Record):
            inner.append((f"{name}.{f.name}", value))
        else:
            lines += _toml_setting(f, value)
    for inner_name, inner_record in inner:
        _toml_table(inner_name, inner_record, lines)


def _toml_setting(f: dataclasses.Field[Any], value: Any) -> list[str]:
    comment = f"# {f.metadata.get('help', '')}"
    if value is None:
        return [comment, f"# {f.name} =   (unset)"]
    return [comment, f"{f.name} = {_toml_value(value)}"]


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return str(value)
