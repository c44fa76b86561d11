"""The paper's Table II re-run in simulation: depth error of calibrated imagined geometry.

Per scenario (paper Sec. IV-D): the ToF sensor measures the metric cloud and depth image from the
start pose; the imagination model produces a distorted reconstruction of the route; each method
calibrates the fused imagined cloud against the measured cloud; the calibrated cloud is rendered
from the first camera (z-buffer) and compared with the ToF depth image on the common valid
pixels: MADE (m) and MARDE (%). The table's mean row and the mean reduction of ``ours`` against
every other method follow the paper's definitions (reduction of the mean error, in percent).

Everything is seeded: one :class:`numpy.random.SeedSequence` per run, one child per scenario.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import TYPE_CHECKING, Any

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.experiments.bench_context import cpu_model
from tadreamer.frames import FloatArray, start_to_cam
from tadreamer.reconstruct import fuse_reconstruction, reconstruction_waypoints
from tadreamer.sim.camera import camera_pose
from tadreamer.sim.distortion import Distortion, DistortionConfig, decompose_linear, fit_linear_map
from tadreamer.sim.imagination import ImaginationConfig, simulate_candidate
from tadreamer.sim.scenarios import get_scenario, list_scenarios
from tadreamer.sim.tof import ToFConfig, measure
from tadreamer.types import Intrinsics

if TYPE_CHECKING:
    from tadreamer.experiments.executor import Executor, Outcome
    from tadreamer.scaled_transform import ScaledTransform

__all__ = [
    "DEFAULT_METHODS",
    "DEPTH_SOURCES",
    "ScenarioRun",
    "Table2Cell",
    "Table2Config",
    "Table2Result",
    "parse_list",
    "route_oracle",
    "run_table2",
    "scenario_cells",
]

#: Methods in the order the table shows them: baselines, ours, ablations.
DEFAULT_METHODS = ("raw", "global-median", "isotropic", "ours", "stage1-only", "stage2-only")
#: Which calibrated points are rendered into the first camera for the depth errors.
DEPTH_SOURCES = ("fused", "first-frame")
#: Paper names of the baselines, for the Markdown caption.
PAPER_NAMES = {"raw": "DA3 (raw)", "global-median": "NavDreamer (global median)"}


@dataclass(frozen=True)
class Table2Config:
    """What to run. ``stride`` subsamples the imagined pixels handed to calibration (every
    stride-th row and column of every frame); depth errors always use the full-resolution cloud."""

    scenarios: tuple[str, ...] = tuple(list_scenarios())
    methods: tuple[str, ...] = DEFAULT_METHODS
    seed: int = 0
    distortion: DistortionConfig | Distortion = field(
        default_factory=DistortionConfig
    )  # ranges, or one fixed
    imagination: ImaginationConfig = field(default_factory=ImaginationConfig)
    tof: ToFConfig = field(default_factory=ToFConfig)
    stride: int = 2
    use_camera_hfov: bool = True  # give calibration the real camera's hfov (κ source "camera-hfov")
    depth_source: str = "fused"  # "fused": the whole calibrated cloud; "first-frame": frame 0's points only

    def __post_init__(self) -> None:
        known = list_scenarios()
        bad = [s for s in self.scenarios if s not in known]
        if bad or not self.scenarios:
            raise ValidationError(f"unknown or no scenarios {bad}; expected some of: {', '.join(known)}")
        if not self.methods or "ours" not in self.methods:
            raise ValidationError("the method list must include 'ours' (reductions are relative to it)")
        if len(set(self.methods)) != len(self.methods) or len(set(self.scenarios)) != len(self.scenarios):
            raise ValidationError("scenarios and methods must not repeat")
        if self.stride < 1:
            raise ValidationError(f"stride must be >= 1, got {self.stride}")
        if self.depth_source not in DEPTH_SOURCES:
            raise ValidationError(
                f"unknown depth source {self.depth_source!r}; expected one of: {', '.join(DEPTH_SOURCES)}"
            )


@dataclass(frozen=True)
class Table2Cell:
    """One scenario × method: depth errors and the calibration's own figures."""

    scenario: str
    method: str
    made_m: float
    marde_percent: float
    valid_pixels: int
    scale: tuple[float, float, float]
    rmse: float
    converged: bool
    warnings: tuple[str, ...]  # the calibration JSON's "code: message" strings
    seconds: float
    waypoint_error_m: float = math.nan  # mean ‖calibrated − true camera centre‖ over frames 1…K−1
    waypoint_dz_m: float = math.nan  # mean |Δz| of the same (flight altitudes)
    waypoint_errors_m: tuple[float, ...] = ()  # per waypoint (frames 1…K−1)
    waypoint_bounds_m: tuple[float, ...] = ()  # the stated uncertainty_m of each (NaN: none)

    @property
    def waypoint_bound_m(self) -> float:
        """The largest stated ``uncertainty_m`` of this cell's waypoints (NaN when none)."""
        finite = [b for b in self.waypoint_bounds_m if math.isfinite(b)]
        return max(finite) if finite else math.nan

    @property
    def voided(self) -> bool:
        """A warning whose code voids the result (target 2 exempts such cells)."""
        from tadreamer.calibration_record import CalibrationWarning

        return any(CalibrationWarning.parse(w).must_not_use for w in self.warnings)

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "method": self.method,
            "made_m": _num(self.made_m),
            "marde_percent": _num(self.marde_percent),
            "valid_pixels": self.valid_pixels,
            "scale": list(self.scale),
            "rmse": _num(self.rmse),
            "converged": self.converged,
            "warnings": list(self.warnings),
            "seconds": self.seconds,
            "waypoint_error_m": _num(self.waypoint_error_m),
            "waypoint_dz_m": _num(self.waypoint_dz_m),
            "waypoint_bound_m": _num(self.waypoint_bound_m),
            "waypoint_errors_m": [_num(v) for v in self.waypoint_errors_m],
            "waypoint_bounds_m": [_num(v) for v in self.waypoint_bounds_m],
        }


@dataclass(frozen=True)
class ScenarioRun:
    """What one scenario's simulation produced: sizes, the realised distortion, and the
    *effective* linear error of frame 0 (imagined/true per axis, fitted with ground-truth
    correspondences: includes the focal error's effect, so the ideal calibration scale is its
    inverse)."""

    scenario: str
    seed: int
    measured_points: int
    imagined_points: int
    tof_valid_pixels: int
    first_frame_hfov_deg: float
    camera_hfov_deg: float
    effective_scale: tuple[float, float, float]
    distortion: dict[str, Any]
    seconds: float
    oracle_made_m: float = math.nan
    oracle_marde_percent: float = math.nan
    oracle_scale: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    # the oracle's mean waypoint error (m): where the map that best fits frame 0's depth puts the
    # route (not a floor: the imagined route's errors are not those of frame 0's points)
    oracle_waypoint_error_m: float = math.nan
    # the route oracle's (issue 21): the best R·diag(s)·p + t fitted to the true route itself, so
    # what is left is the route's own error (pose drift, zoom creep) that no linear map removes
    route_oracle_waypoint_error_m: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        data = {**self.__dict__, "effective_scale": list(self.effective_scale)}
        data.update(
            oracle_made_m=_num(self.oracle_made_m),
            oracle_marde_percent=_num(self.oracle_marde_percent),
            oracle_scale=list(self.oracle_scale),
            oracle_waypoint_error_m=_num(self.oracle_waypoint_error_m),
            route_oracle_waypoint_error_m=_num(self.route_oracle_waypoint_error_m),
        )
        return data


@dataclass(frozen=True)
class Table2Result:
    """All cells, per-scenario runs, and the context the numbers were taken in."""

    config: Table2Config
    cells: tuple[Table2Cell, ...]
    runs: tuple[ScenarioRun, ...]
    started_utc: str
    machine: str
    seconds: float

    def cell(self, scenario: str, method: str) -> Table2Cell:
        for c in self.cells:
            if c.scenario == scenario and c.method == method:
                return c
        raise ValidationError(f"no result for scenario {scenario!r} and method {method!r}")

    def mean(self, method: str) -> tuple[float, float]:
        """Mean MADE (m) and MARDE (%) of a method over the scenarios (NaN cells skipped)."""
        cells = [c for c in self.cells if c.method == method]
        made = [c.made_m for c in cells if math.isfinite(c.made_m)]
        marde = [c.marde_percent for c in cells if math.isfinite(c.marde_percent)]
        return (float(np.mean(made)) if made else math.nan, float(np.mean(marde)) if marde else math.nan)

    def oracle_mean(self) -> tuple[float, float]:
        """Mean MADE (m) / MARDE (%) of the linear oracle (the reference ceiling, not a method)."""
        made = [r.oracle_made_m for r in self.runs if math.isfinite(r.oracle_made_m)]
        marde = [r.oracle_marde_percent for r in self.runs if math.isfinite(r.oracle_marde_percent)]
        return (float(np.mean(made)) if made else math.nan, float(np.mean(marde)) if marde else math.nan)

    def oracle_waypoint_mean(self) -> float:
        """Mean waypoint error (m) of the linear oracle over the scenarios (a reference, not a floor)."""
        err = [r.oracle_waypoint_error_m for r in self.runs if math.isfinite(r.oracle_waypoint_error_m)]
        return float(np.mean(err)) if err else math.nan

    def route_oracle_waypoint_mean(self) -> float:
        """Mean waypoint error (m) of the route oracle over the scenarios (the floor a linear
        calibration of the route can reach)."""
        err = [r.route_oracle_waypoint_error_m for r in self.runs]
        err = [e for e in err if math.isfinite(e)]
        return float(np.mean(err)) if err else math.nan

    def waypoint_coverage(self, method: str) -> dict[str, Any]:
        """How the stated bounds of ``method``'s waypoints hold: the share with error ≤ bound,
        the median bound and error, and the waypoints with error > 0.5 m above their bound in a
        cell without a voiding warning (issue 21's target 2)."""
        err: list[float] = []
        bound: list[float] = []
        silent = 0
        for c in self.cells:
            if c.method != method:
                continue
            for e, b in zip(c.waypoint_errors_m, c.waypoint_bounds_m, strict=True):
                if math.isfinite(e) and math.isfinite(b):
                    err.append(e)
                    bound.append(b)
                    silent += int(e > 0.5 and b < e and not c.voided)
        if not err:
            return {"waypoints": 0}
        e_arr, b_arr = np.array(err), np.array(bound)
        return {
            "waypoints": len(err),
            "covered": float(np.mean(e_arr <= b_arr)),
            "median_bound_m": float(np.median(b_arr)),
            "median_error_m": float(np.median(e_arr)),
            "silent_over_half_metre": silent,
        }

    def waypoint_mean(self, method: str) -> tuple[float, float]:
        """Mean waypoint error and mean |Δz| (m) of a method over the scenarios."""
        cells = [c for c in self.cells if c.method == method]
        err = [c.waypoint_error_m for c in cells if math.isfinite(c.waypoint_error_m)]
        dz = [c.waypoint_dz_m for c in cells if math.isfinite(c.waypoint_dz_m)]
        return (float(np.mean(err)) if err else math.nan, float(np.mean(dz)) if dz else math.nan)

    def reduction(self, versus: str, method: str = "ours") -> tuple[float, float]:
        """Mean-error reduction (%) of ``method`` against ``versus``: 100·(1 − mean_m / mean_v)."""
        m, v = self.mean(method), self.mean(versus)
        return tuple(100.0 * (1.0 - a / b) if b > 0 else math.nan for a, b in zip(m, v, strict=True))  # type: ignore[return-value]

    def to_dict(self) -> dict[str, Any]:
        cfg = self.config
        return {
            "source": "sim",
            "benchmark": "table2-calibration",
            "started_utc": self.started_utc,
            "machine": self.machine,
            "seconds": self.seconds,
            "config": {
                "scenarios": list(cfg.scenarios),
                "methods": list(cfg.methods),
                "seed": cfg.seed,
                "stride": cfg.stride,
                "use_camera_hfov": cfg.use_camera_hfov,
                "depth_source": cfg.depth_source,
                "distortion": {
                    "fixed" if isinstance(cfg.distortion, Distortion) else "ranges": cfg.distortion.to_dict()
                },
                "imagination": {
                    "width": cfg.imagination.camera.width,
                    "height": cfg.imagination.camera.height,
                    "hfov_deg": cfg.imagination.camera.hfov_deg,
                    "duration_s": cfg.imagination.duration_s,
                    "sample_interval_s": cfg.imagination.sample_interval_s,
                },
                "tof": dict(cfg.tof.__dict__),
            },
            "cells": [c.to_dict() for c in self.cells],
            "mean": {
                m: dict(zip(("made_m", "marde_percent"), map(_num, self.mean(m)), strict=True))
                for m in cfg.methods
            },
            "reduction_of_ours_percent": {
                m: dict(zip(("made", "marde"), map(_num, self.reduction(m)), strict=True))
                for m in cfg.methods
                if m != "ours"
            },
            "linear_oracle_mean": dict(
                zip(("made_m", "marde_percent"), map(_num, self.oracle_mean()), strict=True)
            ),
            "waypoint_mean": {
                m: dict(zip(("error_m", "dz_m"), map(_num, self.waypoint_mean(m)), strict=True))
                for m in cfg.methods
            },
            "linear_oracle_waypoint_mean_m": _num(self.oracle_waypoint_mean()),
            "route_oracle_waypoint_mean_m": _num(self.route_oracle_waypoint_mean()),
            "waypoint_coverage": {m: self.waypoint_coverage(m) for m in cfg.methods},
            "runs": [r.to_dict() for r in self.runs],
        }

    def to_markdown(self) -> str:
        """The table as Markdown: one row per scenario, ``MADE / MARDE`` per method, mean row,
        then the mean reduction of ours against each other method."""
        methods = self.config.methods
        head = "| Scenario | " + " | ".join(PAPER_NAMES.get(m, m) for m in methods) + " |"
        lines = [head, "|" + "---|" * (len(methods) + 1)]
        for s in self.config.scenarios:
            row = [_pair(self.cell(s, m).made_m, self.cell(s, m).marde_percent) for m in methods]
            lines.append(f"| {s} | " + " | ".join(row) + " |")
        lines.append("| **Mean** | " + " | ".join(f"**{_pair(*self.mean(m))}**" for m in methods) + " |")
        lines.append("")
        lines.append("Mean error reduction achieved by ours (MADE / MARDE):")
        lines.append("")
        for m in methods:
            if m != "ours":
                a, b = self.reduction(m)
                lines.append(f"- vs {PAPER_NAMES.get(m, m)}: {a:.1f}% / {b:.1f}%")
        oracle = self.oracle_mean()
        if math.isfinite(oracle[0]):
            raw = self.mean("raw") if "raw" in methods else (math.nan, math.nan)
            ceiling = 100.0 * (1.0 - oracle[0] / raw[0]) if raw[0] > 0 else math.nan
            lines.append(
                f"- reference, the linear oracle (best R·diag(s)·p + t fitted to ground truth in the ToF "
                f"view; not a method): mean {_pair(*oracle)}, a {ceiling:.1f}% MADE reduction vs raw"
            )
        lines.append("")
        lines.append("Mean waypoint error / mean |Δz| of the calibrated camera centres (m):")
        lines.append("")
        for m in methods:
            err, dz = self.waypoint_mean(m)
            lines.append(f"- {PAPER_NAMES.get(m, m)}: {err:.3f} / {dz:.3f}")
        oracle_route = self.oracle_waypoint_mean()
        if math.isfinite(oracle_route):
            lines.append(f"- reference, the linear oracle (frame 0's best depth map): {oracle_route:.3f}")
        route_floor = self.route_oracle_waypoint_mean()
        if math.isfinite(route_floor):
            lines.append(f"- reference, the route oracle (the true route's best map): {route_floor:.3f}")
        cover = self.waypoint_coverage("ours")
        if cover.get("waypoints"):
            lines.append(
                f"- ours' stated bounds (uncertainty_m, 95 %): {100 * cover['covered']:.0f}% of "
                f"{cover['waypoints']} waypoints within their bound; median bound "
                f"{cover['median_bound_m']:.3f} m against a median error of {cover['median_error_m']:.3f} m"
            )
        lines.append("")
        lines.append(
            f"Cells are MADE (m) / MARDE (%) on the common valid ToF pixels of the first camera "
            f"(depth rendered from the {self.config.depth_source} calibrated cloud); simulated "
            f"(tadreamer.sim, seed {self.config.seed}); {self.machine}; {self.started_utc}."
        )
        return "\n".join(lines) + "\n"


def _num(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def _pair(made: float, marde: float) -> str:
    if not (math.isfinite(made) and math.isfinite(marde)):
        return "n/a"
    return f"{made:.3f} / {marde:.2f}"


def run_table2(
    config: Table2Config | None = None,
    progress: Callable[[str], None] | None = None,
    calibrate_fn: Callable[..., Any] | None = None,
    executor: Executor | None = None,
) -> Table2Result:
    """Run the benchmark. ``progress`` receives one line per finished step; ``calibrate_fn``
    defaults to :func:`tadreamer.calibration.calibrate` (injectable for tests). The scenarios are
    independent cells (:func:`scenario_cells`) run through ``executor`` (default: in-process, one
    after another; :mod:`tadreamer.experiments.executor`): the same numbers wherever they run."""
    from tadreamer.experiments.executor import SerialExecutor, Task

    cfg = config or Table2Config()
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    tasks = [Task(scenario_cells, (cfg, name, calibrate_fn), name=name) for name in cfg.scenarios]

    def done(outcome: Outcome[tuple[ScenarioRun, list[Table2Cell]]]) -> None:
        if outcome.ok and outcome.value is not None:
            _say_cells(say, *outcome.value)

    outcomes = (executor or SerialExecutor()).run(tasks, on_result=done)
    cells: list[Table2Cell] = []
    runs: list[ScenarioRun] = []
    for outcome in outcomes:
        run, scenario_cells_ = outcome.unwrap()
        runs.append(run)
        cells.extend(scenario_cells_)
    return Table2Result(cfg, tuple(cells), tuple(runs), stamp, cpu_model(), time.perf_counter() - started)


def _say_cells(say: Callable[[str], None], run: ScenarioRun, cells: Sequence[Table2Cell]) -> None:
    points = f"{run.measured_points} measured, {run.imagined_points} imagined points"
    say(f"{run.scenario}: {points} ({run.seconds:.1f} s)")
    for c in cells:
        say(f"  {c.method}: MADE {c.made_m:.3f} m, MARDE {c.marde_percent:.2f} % ({c.seconds:.1f} s)")


def scenario_cells(
    cfg: Table2Config, name: str, calibrate_fn: Callable[..., Any] | None = None
) -> tuple[ScenarioRun, list[Table2Cell]]:
    """One scenario of the table: simulate it, calibrate with every method, score the depth.

    A pure function of ``(cfg, name)``: the scenario's draws come from its own child of
    ``SeedSequence(cfg.seed)``, whatever else runs, so cells can run in any order or process.
    """
    from tadreamer.calibration import calibrate as _calibrate
    from tadreamer.calibration import depth_errors, render_depth

    calibrate = calibrate_fn or _calibrate
    children = np.random.SeedSequence(cfg.seed).spawn(len(list_scenarios()))
    camera_hfov = math.radians(cfg.imagination.camera.hfov_deg)
    cells: list[Table2Cell] = []
    t0 = time.perf_counter()
    scenario = get_scenario(name)
    child = children[list_scenarios().index(name)]  # its draws do not depend on the others run
    imagine_seed, tof_seed = (int(v) for v in child.generate_state(2))
    # 1. Observation: the ToF frame at the start pose (co-located with the camera).
    tof = measure(
        scenario.scene, camera_pose(scenario.T_world_start), cfg.tof, np.random.default_rng(tof_seed)
    )
    measured = tof.cloud_in_start(scenario.T_world_start)
    # 2. Imagination: distorted reconstruction of the route; fused imagined cloud in start.
    imagined = simulate_candidate(
        scenario, seed=imagine_seed, distortion=cfg.distortion, config=cfg.imagination
    )
    full = fuse_reconstruction(imagined.reconstruction, stride=1)
    subsample = fuse_reconstruction(imagined.reconstruction, stride=cfg.stride)
    image_hfov = imagined.reconstruction.intrinsics[0].hfov
    first = full.attributes["frame"] == 0
    truth0 = imagined.true_points[0].reshape(-1, 3)
    B, _ = fit_linear_map(truth0[np.isfinite(truth0).all(axis=1)], full.points[first])
    effective_scale, _ = decompose_linear(B)
    run = ScenarioRun(
        scenario=name,
        seed=imagine_seed,
        measured_points=len(measured),
        imagined_points=len(subsample),
        tof_valid_pixels=int(tof.valid.sum()),
        first_frame_hfov_deg=math.degrees(image_hfov),
        camera_hfov_deg=cfg.imagination.camera.hfov_deg,
        effective_scale=tuple(float(v) for v in effective_scale),  # type: ignore[arg-type]
        distortion=imagined.distortion.to_dict(),
        seconds=time.perf_counter() - t0,
    )
    evaluated = full if cfg.depth_source == "fused" else full.select(first)
    oracle = linear_oracle(truth0, full.points[first], tof.intrinsics, cfg.tof)
    oracle_depth = render_depth(start_to_cam(oracle.apply(evaluated.points)), tof.intrinsics)
    oracle_err = depth_errors(oracle_depth, tof.depth)
    run = dataclasses.replace(
        run,
        oracle_made_m=oracle_err.made_m,
        oracle_marde_percent=oracle_err.marde_percent,
        oracle_scale=tuple(float(v) for v in oracle.scale),  # type: ignore[arg-type]
    )
    centres = reconstruction_waypoints(imagined.reconstruction, imagined.timeline).positions[1:]
    true_centres = imagined.T_start_cam_true[1:, :3, 3]
    if len(centres):
        oracle_off = np.linalg.norm(oracle.apply(centres) - true_centres, axis=1)
        route_map = route_oracle(
            reconstruction_waypoints(imagined.reconstruction, imagined.timeline).positions,
            imagined.T_start_cam_true[:, :3, 3],
        )
        route_off = np.linalg.norm(route_map.apply(centres) - true_centres, axis=1)
        run = dataclasses.replace(
            run,
            oracle_waypoint_error_m=float(np.mean(oracle_off)),
            route_oracle_waypoint_error_m=float(np.mean(route_off)),
        )
    # 3. Each method: calibrate, render the calibrated cloud from the first camera, compare.
    for method in cfg.methods:
        t1 = time.perf_counter()
        calib = calibrate(
            subsample,
            measured,
            image_hfov,
            method=method,
            camera_hfov=camera_hfov if cfg.use_camera_hfov else None,
        )
        calib_s = time.perf_counter() - t1
        pred = render_depth(start_to_cam(calib.apply_points(evaluated.points)), tof.intrinsics)
        err = depth_errors(pred, tof.depth)
        off = calib.apply_points(centres) - true_centres
        errors = np.linalg.norm(off, axis=1)
        bounds = calib.waypoint_uncertainty(centres)
        cells.append(
            Table2Cell(
                scenario=name,
                method=method,
                made_m=err.made_m,
                marde_percent=err.marde_percent,
                valid_pixels=err.valid_pixels,
                scale=tuple(float(v) for v in calib.scale),  # type: ignore[arg-type]
                rmse=float(calib.rmse),
                converged=bool(calib.converged),
                warnings=tuple(str(w) for w in calib.warnings),
                seconds=calib_s,
                waypoint_error_m=float(np.mean(errors)) if len(off) else math.nan,
                waypoint_dz_m=float(np.mean(np.abs(off[:, 2]))) if len(off) else math.nan,
                waypoint_errors_m=tuple(float(v) for v in errors),
                waypoint_bounds_m=tuple(float(v) for v in bounds),
            )
        )
    return run, cells


def linear_oracle(
    true_points: FloatArray, imagined_points: FloatArray, intrinsics: Intrinsics, tof: ToFConfig
) -> ScaledTransform:
    """The best map q = R·diag(s)·p + t from frame 0's imagined points to their true points, by
    least squares over the pixels whose true point the ToF could see (inside its image and range).

    A reference for what any calibration of this form can reach (it uses ground truth, so it is
    not a method): the non-linear imagination errors it cannot remove are the floor of Table II.
    ``true_points`` (H·W, 3) with NaN where the pixel saw nothing, ``imagined_points`` (M, 3) the
    frame's reconstructed points in the same pixel order (M = finite true points).
    """
    from tadreamer.calibration.estimators import AnisotropicSimilarityEstimator
    from tadreamer.scaled_transform import ScaledTransform

    finite = np.isfinite(true_points).all(axis=1)
    truth, imagined_points = true_points[finite], np.asarray(imagined_points, dtype=np.float64)
    cam = start_to_cam(truth)
    K = intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K.fx * cam[:, 0] / cam[:, 2] + K.cx
        v = K.fy * cam[:, 1] / cam[:, 2] + K.cy
    ranges = np.linalg.norm(cam, axis=1)
    seen = (cam[:, 2] > 0) & (u >= -0.5) & (u < K.width - 0.5) & (v >= -0.5) & (v < K.height - 0.5)
    seen &= (ranges >= tof.min_range) & (ranges <= tof.max_range)
    if seen.sum() < 10:
        return ScaledTransform.identity()
    weights = np.full(int(seen.sum()), 1.0 / seen.sum())
    estimator = AnisotropicSimilarityEstimator(
        np.full(3, 1e-3), np.full(3, 1e3), inner_iterations=5000, inner_tolerance=1e-14
    )
    return estimator.estimate(imagined_points[seen], truth[seen], weights, ScaledTransform.identity())


def route_oracle(imagined_centres: FloatArray, true_centres: FloatArray) -> ScaledTransform:
    """The best map q = R·diag(s)·p + t from the imagined camera centres (K, 3) to the true ones,
    by least squares (issue 21's reference for the waypoints; ground truth, not a method)."""
    from tadreamer.calibration.estimators import AnisotropicSimilarityEstimator
    from tadreamer.scaled_transform import ScaledTransform

    p = np.asarray(imagined_centres, dtype=np.float64)
    q = np.asarray(true_centres, dtype=np.float64)
    if len(p) < 3:
        return ScaledTransform.identity()
    estimator = AnisotropicSimilarityEstimator(
        np.full(3, 1e-3), np.full(3, 1e3), inner_iterations=5000, inner_tolerance=1e-14
    )
    return estimator.estimate(p, q, np.full(len(p), 1.0 / len(p)), ScaledTransform.identity())


def parse_list(text: str | None, valid: Sequence[str], what: str) -> tuple[str, ...] | None:
    """Comma-separated names → tuple, checked against ``valid`` (None passes through)."""
    if text is None:
        return None
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in valid]
    if bad or not names:
        raise ValidationError(
            f"unknown {what} {bad or text!r}; expected a comma-separated list of: {', '.join(valid)}"
        )
    return names
