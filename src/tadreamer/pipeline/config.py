"""The run's configuration: typed records read from one TOML file (``tadreamer run --config``).

::

    [run]                  out = "runs/x"          cache = true        # the model-call cache
    [observation]          folder = "obs/"                             # an observation folder, or
                           bag = "x.bag"           extrinsics = "t.toml"   # a ROS bag (extract), or
                           frames = "frames/"      measured = "cloud.ply"  # images + a measured cloud
                           camera = "camera.json"  hfov_deg = 80       frame_interval_s = 0.25
                           world = "world.toml"    instruction = "…"   # overrides instruction.txt
    [observation.extract]  cloud_topic, image_topic, odom_topic, camera_info_topic, tf_topic,
                           start_s, duration_s, min_confidence       # the bag's (tadreamer extract)
    [imagine] …            the imagine command's tables, unchanged (docs/imagine.md), with
                           [imagine.vlm.options] / [imagine.video.options]: the backend's own
    [reconstruct]          backend = "da3"   model, weights, device = "auto", interval_s = 0.5
    [reconstruct.options]  the backend's own (da3: process_res, half; docs/backends.md)
    [calibrate]            method = "ours"   camera_hfov = true
    [calibrate.options]    CalibrationOptions, nested as in docs/calibration.md
    [feedback]             enabled = true  corrective_rounds = 1  max_rmse_m = 0.5  axis_extent_m = 0.5
    [plan]                 robot = "robot.toml" (or an inline [plan.robot] table)  bag = false
                           modes = "repair" (or "strict")  prefer_ground = false
    [report]               html = true     rerun = false   # run.rrd, extra [viz]

Every section is one schema (:mod:`tadreamer.schema`): :func:`load_run_config` checks types,
ranges and unknown keys, and :meth:`RunConfig.validate` checks the whole (the calibration method
and options, the robot, the backends and their options) before any stage runs; an error is one
line naming the file and the dotted key (``run.toml: plan.robot.radius: must be > 0, …``). The
settings that carry a ``flag`` are ``tadreamer run``'s options (:func:`run_flags`).

Paths are relative to the config file's folder. Flags override the file (:meth:`RunConfig.with_overrides`).
Keys never go in the file: only the *names* of the environment variables that hold them.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tadreamer.errors import ConfigError
from tadreamer.imagine.config import ConfigFile, ImagineConfig, imagine_from_table
from tadreamer.io.tomlfile import read_toml
from tadreamer.schema import SettingError, check_record, keys, parse_record, setting

__all__ = [
    "CalibrateSettings",
    "FeedbackSettings",
    "Flag",
    "ObservationSettings",
    "PlanSettings",
    "ReconstructSettings",
    "ReportSettings",
    "RunConfig",
    "RunSettings",
    "load_run_config",
    "run_flags",
]


@dataclass(frozen=True)
class RunSettings:
    """``[run]``: the run folder and whether model calls go through the content cache."""

    out: Path | None = setting(None, "Run folder (\\[run] out).", flag="--out -o", metavar="DIR")
    cache: bool = setting(True, "Call the models even when a cached reply exists.", flag="--no-cache")


@dataclass(frozen=True)
class ExtractSettings:
    """``[observation.extract]``: what ``tadreamer extract`` reads from the bag."""

    cloud_topic: str | None = setting(None, "PointCloud2 topic")
    image_topic: str | None = setting(None, "Image or CompressedImage topic")
    odom_topic: str | None = setting(None, "Odometry topic")
    camera_info_topic: str | None = setting(None, "CameraInfo topic")
    tf_topic: str | None = setting(None, "TFMessage topic with the sensor extrinsics")
    start_s: float | None = setting(None, "window start after the bag's first message (s)", minimum=0.0)
    duration_s: float | None = setting(None, "window length (s)", minimum=0.0, strict=True)
    min_confidence: float | None = setting(None, "drop points below this confidence", minimum=0.0)


EXTRACT_KEYS = tuple(f.name for f in dataclasses.fields(ExtractSettings))
_OBSERVATION_PATHS = ("folder", "bag", "frames", "measured", "camera", "extrinsics", "world")


@dataclass(frozen=True)
class ObservationSettings:
    """Where the observation comes from: exactly one of ``folder`` (an observation folder, from
    ``tadreamer extract`` or the simulator), ``bag`` (extracted into the run) or ``frames`` with
    ``measured`` (images and a measured cloud; ``camera`` a camera.json or ``hfov_deg``, ``extrinsics``
    a T_cam_sensor file, ``world`` a T_world_start file, ``frame_interval_s`` when no frames.json
    gives times). ``instruction`` replaces the observation's instruction for the imagine stage."""

    folder: Path | None = setting(None, "An observation folder.", flag="--observation", metavar="DIR")
    bag: Path | None = setting(None, "A ROS bag to extract.", flag="--bag", metavar="FILE")
    frames: Path | None = setting(
        None, "A folder of images (with --measured).", flag="--frames", metavar="DIR"
    )
    measured: Path | None = setting(
        None, "The measured metric cloud (with --frames).", flag="--measured", metavar="CLOUD"
    )
    camera: Path | None = setting(None, "camera.json of a frames source")
    hfov_deg: float | None = setting(None, "the camera's horizontal FoV (°)", minimum=0.0, strict=True,
                                     maximum=179.0)  # fmt: skip
    frame_interval_s: float = setting(0.25, "seconds between frames without a frames.json", minimum=0.0,
                                      strict=True)  # fmt: skip
    extrinsics: Path | None = setting(None, "T_cam_sensor file (bag or frames source)")
    world: Path | None = setting(None, "T_world_start file (frames source)")
    instruction: str | None = setting(
        None, "The instruction (replaces instruction.txt).", flag="--instruction", metavar="TEXT"
    )
    extract: Mapping[str, Any] = setting(help="[observation.extract]", factory=dict)

    @property
    def kind(self) -> str:
        return "folder" if self.folder else "bag" if self.bag else "frames"

    @property
    def source(self) -> Path:
        path = self.folder or self.bag or self.frames
        assert path is not None  # checked in validate()
        return path

    def check(self) -> None:
        """Types and ranges (the extract table too)."""
        check_record(self, "observation")
        parse_record(ExtractSettings, self.extract, "observation.extract")

    def validate(self) -> None:
        """:meth:`check`, and exactly one source with the keys that go with it."""
        self.check()
        given = [k for k in ("folder", "bag", "frames") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ConfigError(
                "the observation needs exactly one source: [observation] folder (--observation), bag "
                f"(--bag) or frames with measured (--frames, --measured); got {', '.join(given) or 'none'}"
            )
        if self.frames is not None and self.measured is None:
            raise SettingError("observation.measured", "a frames source needs measured (--measured CLOUD)")
        if self.frames is None:
            for key in ("measured", "camera", "hfov_deg", "world"):
                if getattr(self, key) is not None:
                    raise SettingError(f"observation.{key}", "applies to a frames source only")
        if self.folder is not None and self.extrinsics is not None:
            raise SettingError("observation.extrinsics", "applies to a bag or frames source, not a folder")
        if self.extract and self.bag is None:
            raise SettingError("observation.extract", "applies to a bag source only")
        if self.instruction is not None and not self.instruction.strip():
            raise SettingError("observation.instruction", "the instruction is empty")

    def to_dict(self) -> dict[str, Any]:
        out = {k: (str(v) if isinstance(v, Path) else v) for k, v in _fields(self).items()}
        out["extract"] = dict(self.extract)
        return out


@dataclass(frozen=True)
class ReconstructSettings:
    """The reconstruction backend (da3, navdreamer or sim: the backend registry), its model,
    weights and own ``options``, the device, and the frame sampling interval (paper: 0.5 s)."""

    backend: str = setting("da3", "Reconstruction backend.", flag="--recon-backend", metavar="{recon}")
    model: str | None = setting(None, "DA3 model.", flag="--recon-model", metavar="NAME")
    weights: Path | None = setting(
        None, "Reconstruction weights (file or folder).", flag="--weights", metavar="PATH"
    )
    device: str = setting("auto", "auto | cpu | cuda[:N] | mps.", flag="--device", metavar="DEV")
    interval_s: float = setting(0.5, "frame sampling interval (s)", minimum=0.0, strict=True)
    options: Mapping[str, Any] = setting(help="[reconstruct.options]: the backend's own", factory=dict)

    def validate(self) -> None:
        check_record(self, "reconstruct")

    def to_dict(self) -> dict[str, Any]:
        out = {k: (str(v) if isinstance(v, Path) else v) for k, v in _fields(self).items()}
        if not self.options:  # a default run hashes as before
            out.pop("options")
        else:
            out["options"] = dict(self.options)
        return out


@dataclass(frozen=True)
class CalibrateSettings:
    """The calibration method (one of the calibration registry's), whether the real camera's hfov
    sets κ (when camera.json has it), and the nested
    :class:`~tadreamer.calibration.CalibrationOptions` as a table."""

    method: str = setting("ours", "the calibration method (docs/calibration.md)")
    camera_hfov: bool = setting(True, "the real camera's hfov sets κ")
    options: Mapping[str, Any] = setting(help="[calibrate.options]: CalibrationOptions", factory=dict)

    def validate(self) -> None:
        """The method is registered and the options build (unknown keys, ranges)."""
        from tadreamer.calibration.options import options_from_table
        from tadreamer.calibration.registry import METHODS

        if self.method not in METHODS:
            raise SettingError(
                "calibrate.method",
                f"unknown calibration method {self.method!r}; expected one of: {', '.join(METHODS)}",
            )
        options_from_table(dict(self.options), "calibrate.options")

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, "camera_hfov": self.camera_hfov, "options": dict(self.options)}


@dataclass(frozen=True)
class FeedbackSettings:
    """Geometric feedback (docs/pipeline.md): reject a selected video that calibration cannot ground
    and take the next-best valid candidate (the VLM chooses among the rest).

    ``corrective_rounds``: imagine rounds at most once every valid candidate is rejected;
    ``max_rmse_m``: a calibration residual above this rejects the video; ``axis_extent_m``: an
    unobservable horizontal scale axis rejects it when the calibrated waypoints span more than this
    along it (the vertical axis: whenever the route flies).
    """

    enabled: bool = setting(
        True, "Plan on the selected video even when calibration rejects it.", flag="--no-feedback"
    )
    corrective_rounds: int = setting(1, "imagine rounds once every valid candidate is rejected", minimum=0)
    max_rmse_m: float = setting(0.5, "a residual above this rejects the video (m)", minimum=0.0, strict=True)
    axis_extent_m: float = setting(0.5, "extent along an unobservable axis that rejects (m)", minimum=0.0,
                                   strict=True)  # fmt: skip

    def validate(self) -> None:
        check_record(self, "feedback")

    def to_dict(self) -> dict[str, Any]:
        return _fields(self)


@dataclass(frozen=True)
class PlanSettings:
    """The robot: a TOML file (``robot``) or an inline table (``robot_table``, [plan.robot]);
    whether to also write ``plan/path.bag``; the planner's mode policy (``modes``: every candidate is
    first planned with its video's mode labels; ``repair``, the default, then lets the planner fly
    around the blocked ground legs of the first candidate none of them could be planned as, as the
    last resort; ``strict`` never repairs) and ``prefer_ground`` (with repair: roll a flight whose
    ground path is free and cheaper, for "fly only if you must")."""

    robot: Path | None = setting(None, "Robot TOML for the planner.", flag="--robot", metavar="FILE")
    robot_table: Mapping[str, Any] = setting(help="[plan.robot]: the robot inline", factory=dict)
    bag: bool = setting(False, "also write plan/path.bag")
    modes: str = setting("repair", "the planner's mode policy", choices=("strict", "repair"))
    prefer_ground: bool = setting(False, "with repair: roll a flight whose ground path is free and cheaper")

    def validate(self) -> None:
        """The robot (the file when it exists: a missing one is the caller's check) builds."""
        from tadreamer.planning.config import load_robot_config, robot_config_from_dict

        check_record(self, "plan")
        if self.robot is not None and self.robot_table:
            raise SettingError(
                "plan.robot", "give the robot once: [plan] robot = FILE or a [plan.robot] table"
            )
        if self.robot_table:
            robot_config_from_dict(dict(self.robot_table), None, prefix="plan.robot")
        elif self.robot is not None and Path(self.robot).is_file():
            load_robot_config(self.robot)

    def to_dict(self) -> dict[str, Any]:
        return {
            "robot": None if self.robot is None else str(self.robot),
            "robot_table": dict(self.robot_table),
            "bag": self.bag,
            "modes": self.modes,
            "prefer_ground": self.prefer_ground,
        }


@dataclass(frozen=True)
class ReportSettings:
    """``html``: write ``report.html`` at the run's root (on failure too); ``rerun``: also write
    ``run.rrd`` for the Rerun viewer (extra ``[viz]``) when a trajectory was planned."""

    html: bool = setting(True, "write report.html")
    rerun: bool = setting(
        False, "Also write OUT/run.rrd for the Rerun viewer (extra \\[viz]).", flag="--rerun"
    )

    def to_dict(self) -> dict[str, Any]:
        return _fields(self)


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs, as read from the config file and the flags."""

    out: Path | None = None
    cache: bool = True
    observation: ObservationSettings = field(default_factory=ObservationSettings)
    imagine: ConfigFile = field(default_factory=lambda: ConfigFile(None))
    reconstruct: ReconstructSettings = field(default_factory=ReconstructSettings)
    calibrate: CalibrateSettings = field(default_factory=CalibrateSettings)
    feedback: FeedbackSettings = field(default_factory=FeedbackSettings)
    plan: PlanSettings = field(default_factory=PlanSettings)
    report: ReportSettings = field(default_factory=ReportSettings)
    source: Path | None = None  # the config file, if any

    def check(self) -> RunConfig:
        """Every section's values: types and ranges, the calibration method and options, the
        robot, the imagine settings (what flags cannot complete); returns self. An error names the
        config file and the dotted key."""
        try:
            check_record(RunSettings(self.out, self.cache), "run")
            self.observation.check()
            check_record(self.imagine.config, "imagine")
            self.reconstruct.validate()
            self.calibrate.validate()
            self.feedback.validate()
            self.plan.validate()
            check_record(self.report, "report")
        except SettingError as exc:
            raise exc.at(self.source) from None
        return self

    def validate(self) -> RunConfig:
        """The whole run checked before any stage runs: :meth:`check`, a source and an output
        folder, and the backends (names, options, coherence: the backend registry); returns self.
        Files named are read only by the stages (the CLI checks that they exist)."""
        from tadreamer.pipeline.backends import choose_backends

        self.check()
        try:
            if self.out is None:
                raise SettingError("run.out", "the run needs an output folder: [run] out = DIR or --out DIR")
            self.observation.validate()
        except SettingError as exc:
            raise exc.at(self.source) from None
        choose_backends(self)
        return self

    def with_overrides(self, **flags: Any) -> RunConfig:
        """A copy with flag values over the file's; None values (flags not given) change nothing.

        Keys: ``out``, ``cache``; ``observation.<field>``; ``imagine.<ImagineConfig field>``;
        ``imagine.vlm.<key>``, ``imagine.video.<key>``, ``imagine.sim.<key>``;
        ``reconstruct.<field>``, ``calibrate.<field>``, ``feedback.<field>``, ``plan.<field>``.
        """
        top: dict[str, Any] = {}
        parts: dict[str, dict[str, Any]] = {}
        for key, value in flags.items():
            if value is None:
                continue
            section, _, name = key.partition(".")
            if not name:
                top[section] = value
            else:
                parts.setdefault(section, {})[name] = value
        out = dataclasses.replace(self, **top)
        for section, values in parts.items():
            if section == "imagine":
                out = dataclasses.replace(out, imagine=_imagine_overrides(out.imagine, values))
            else:
                current = getattr(out, section)
                if section == "observation" and {"folder", "bag", "frames"} & set(values):
                    # a source given as a flag replaces the file's source
                    current = dataclasses.replace(current, folder=None, bag=None, frames=None, measured=None)
                out = dataclasses.replace(out, **{section: dataclasses.replace(current, **values)})
        return out

    def to_dict(self) -> dict[str, Any]:
        """The effective configuration (printed, and saved in run.json after redaction)."""
        imagine = self.imagine
        return {
            "config_file": None if self.source is None else str(self.source),
            "out": None if self.out is None else str(self.out),
            "cache": self.cache,
            "observation": self.observation.to_dict(),
            "imagine": {
                **imagine.config.to_dict(),
                "vlm": dict(imagine.section("vlm")),
                "video": dict(imagine.section("video")),
                "sim": dict(imagine.section("sim")),
                "prompts": imagine.prompts.to_dict(),
            },
            "reconstruct": self.reconstruct.to_dict(),
            "calibrate": self.calibrate.to_dict(),
            "feedback": self.feedback.to_dict(),
            "plan": self.plan.to_dict(),
            "report": self.report.to_dict(),
        }


def _fields(record: Any) -> dict[str, Any]:
    return {f.name: getattr(record, f.name) for f in dataclasses.fields(record)}


def _imagine_overrides(settings: ConfigFile, values: Mapping[str, Any]) -> ConfigFile:
    loop = {k: v for k, v in values.items() if "." not in k}
    sections = {name: dict(table) for name, table in settings.sections.items()}
    for key, value in values.items():
        if "." in key:
            section, _, name = key.partition(".")
            sections.setdefault(section, {})[name] = value
    return ConfigFile(settings.path, settings.config.replace(**loop), settings.prompts, sections)


# --------------------------------------------------------------------------- the file

_SECTIONS = ("run", "observation", "imagine", "reconstruct", "calibrate", "feedback", "plan", "report")


def load_run_config(path: str | Path | None) -> RunConfig:
    """Read a run config TOML (None: every default) and check every section's values
    (:meth:`RunConfig.check`). Any problem is one :class:`SettingError` naming the file and the key."""
    if path is None:
        return RunConfig()
    p = Path(path)
    data = read_toml(p, "config file")
    try:
        config = _parse(p, data)
    except SettingError as exc:
        raise exc.at(p) from None
    return config.check()


def _parse(p: Path, data: Mapping[str, Any]) -> RunConfig:
    for key, value in data.items():
        if key not in _SECTIONS:
            raise SettingError(key, f"unknown table [{key}]; known tables: {', '.join(_SECTIONS)}")
        if not isinstance(value, dict):
            raise SettingError(key, f"[{key}] must be a table")
    base = p.parent

    def section(cls: type[Any], name: str, table: Mapping[str, Any] | None = None) -> Any:
        return parse_record(cls, data.get(name, {}) if table is None else table, name, base)

    run = section(RunSettings, "run")
    plan_table = dict(data.get("plan", {}))
    robot = plan_table.pop("robot", None)
    if robot is not None and not isinstance(robot, str | dict):
        raise SettingError("plan.robot", f"must be a path or a table, but got {robot!r}")
    plan = section(PlanSettings, "plan", plan_table)
    plan = dataclasses.replace(
        plan,
        robot=section(PlanSettings, "plan", {"robot": robot}).robot if isinstance(robot, str) else None,
        robot_table=robot if isinstance(robot, dict) else {},
    )
    return RunConfig(
        out=run.out,
        cache=run.cache,
        observation=section(ObservationSettings, "observation"),
        imagine=imagine_from_table(data["imagine"], p) if "imagine" in data else ConfigFile(None),
        reconstruct=section(ReconstructSettings, "reconstruct"),
        calibrate=section(CalibrateSettings, "calibrate"),
        feedback=section(FeedbackSettings, "feedback"),
        plan=plan,
        report=section(ReportSettings, "report"),
        source=p,
    )


# --------------------------------------------------------------------------- flags


@dataclass(frozen=True)
class Flag:
    """A ``tadreamer run`` option made from a setting: ``key`` (dotted, as
    :meth:`RunConfig.with_overrides` takes it), its option names, value type (``bool``: a switch
    that sets the opposite of the default), metavar, help and the setting's minimum."""

    key: str
    names: tuple[str, ...]
    kind: Any
    default: Any
    metavar: str | None
    help: str
    minimum: float | None = None

    @property
    def switch(self) -> bool:
        return self.kind is bool

    @property
    def param(self) -> str:
        """The Python parameter name (``imagine_vlm_model``)."""
        return self.key.replace(".", "_")


def run_flags() -> list[Flag]:
    """Every setting of the run config that declares a ``flag``, in the sections' order."""
    from tadreamer.imagine.config import SECTION_SCHEMAS

    tables: list[tuple[str, type[Any]]] = [
        ("", RunSettings),
        ("observation", ObservationSettings),
        ("imagine", ImagineConfig),
        *((f"imagine.{name}", cls) for name, cls in SECTION_SCHEMAS.items()),
        ("reconstruct", ReconstructSettings),
        ("calibrate", CalibrateSettings),
        ("feedback", FeedbackSettings),
        ("plan", PlanSettings),
        ("report", ReportSettings),
    ]
    flags = []
    for prefix, cls in tables:
        for key, hint, f in keys(cls, prefix):
            if f.metadata.get("flag"):
                arms = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
                names = tuple(f.metadata["flag"].split())
                meta = f.metadata
                text, minimum = meta.get("help", ""), meta.get("minimum")
                flags.append(Flag(key, names, arms[0], f.default, meta.get("metavar"), text, minimum))
    return flags
