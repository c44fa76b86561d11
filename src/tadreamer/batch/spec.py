"""The batch spec: a TOML file listing runs, or products of lists that expand into runs.

::

    [batch]                      # all optional
    budget_videos = 40           # generations requested at most, all runs together (--budget-videos)
    max_concurrent_videos = 2    # remote generations in flight at once, whole batch
    videos_per_minute = 6        # remote submissions a minute, whole batch
    cpus_per_run = 1             # what each run declares to Ray
    gpus_per_run = 0             # default: 1 when it reconstructs with da3/navdreamer on a GPU

    [defaults]                   # every run's, under its own keys
    config = "run.toml"          # a run config (docs/pipeline.md), paths relative to this file
    overrides = { "imagine.candidates" = 3 }

    [[runs]]                     # one entry, a run per seed: NAME-seedS (or NAME with no seeds)
    name = "red-box"
    scenario = "red-box-2"       # the source: scenario (simulated, sim backends), observation,
    seeds = [0, 1]               #   bag, or frames with measured
    instruction = "…"            # over the observation's instruction.txt

    [[product]]                  # every combination of the lists is a run
    name = "{scenario}-i{instruction}-seed{seed}"
    scenario = ["notice", "red-box-1"]
    instruction = ["Go to the notice board.", "Stop at the notice board."]
    seeds = [0, 1]

A run's ``overrides`` are the run config's keys as dotted names (``"plan.modes"``,
``"imagine.video.model"``, ``"calibrate.options"``), nested tables or quoted keys alike, each
checked against the config's fields and types. A scenario run is the demo's (``tadreamer demo``):
the scenario's simulated observation, the sim backends, the scenario's robot; its ``sim`` table
sets the simulated camera (``width``, ``height``, ``fps``) and sensor (``tof_width``, ``tof_height``,
``frames``). Everything it writes is labelled simulated. ``[batch]`` and ``sim`` are schemas of
:mod:`tadreamer.schema` (:class:`BatchSettings`, :class:`SimSettings`): errors name the key.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tadreamer.errors import ConfigError, InputFileError
from tadreamer.io.tomlfile import read_toml
from tadreamer.schema import SettingError, parse_record, setting, unknown_key

if typing.TYPE_CHECKING:
    from tadreamer.pipeline.config import RunConfig

__all__ = ["SOURCES", "BatchSettings", "BatchSpec", "RunSpec", "SimSettings", "load_spec"]

#: A run's observation source: exactly one of these keys.
SOURCES = ("scenario", "observation", "bag", "frames")
_RUN_KEYS = (*SOURCES, "name", "measured", "instruction", "seeds", "config", "overrides", "sim")
_DEFAULT_KEYS = ("config", "overrides", "instruction", "seeds", "sim")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_PLACEHOLDER = re.compile(r"\{([a-z_]+)\}")
#: Keys a batch sets itself (the run folder, the source, the seed), never an override.
_RESERVED = {"out", "observation.folder", "observation.bag", "observation.frames", "observation.measured",
             "observation.instruction", "imagine.seed"}  # fmt: skip


@dataclass(frozen=True)
class BatchSettings:
    """``[batch]``: the batch-wide limits and what each run declares to Ray."""

    budget_videos: int | None = setting(None, "generations requested at most, all runs together", minimum=1)
    max_concurrent_videos: int | None = setting(None, "remote generations in flight at once", minimum=1)
    videos_per_minute: float | None = setting(None, "remote submissions a minute", minimum=0, strict=True)
    cpus_per_run: float = setting(1.0, "CPUs each run declares", minimum=0, strict=True)
    gpus_per_run: float | None = setting(None, "GPUs each run declares (unset: from its backend)", minimum=0)


@dataclass(frozen=True)
class SimSettings:
    """A scenario run's ``sim`` table: the simulated camera and sensor (unset: the demo's)."""

    width: int | None = setting(None, "camera width (px)", minimum=1, strict=True)
    height: int | None = setting(None, "camera height (px)", minimum=1, strict=True)
    fps: float | None = setting(None, "imagined clips' frame rate", minimum=0, strict=True)
    hfov_deg: float | None = setting(None, "camera hfov (°)", minimum=0, strict=True)
    tof_width: int | None = setting(None, "ToF width (px)", minimum=1, strict=True)
    tof_height: int | None = setting(None, "ToF height (px)", minimum=1, strict=True)
    frames: int | None = setting(None, "observation frames", minimum=1, strict=True)


@dataclass(frozen=True)
class RunSpec:
    """One run of the batch: its folder name, observation source, instruction, seed, base config
    file and overrides (dotted keys, checked), and the sim camera of a scenario source."""

    name: str
    kind: str  # one of SOURCES
    source: str  # a scenario's name, or a path (absolute)
    measured: str | None = None
    instruction: str | None = None
    seed: int | None = None
    config: str | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    sim: Mapping[str, Any] = field(default_factory=dict)

    @property
    def simulated_source(self) -> bool:
        return self.kind == "scenario"

    def run_config(self, out: Path, observation: Path | None = None) -> RunConfig:
        """The run's config: the base config (or a scenario's demo config) with the overrides, the
        source, instruction and seed, into ``out``. A scenario run needs its rendered
        ``observation`` folder (a placeholder does to check the config)."""
        from tadreamer.pipeline.config import RunConfig, load_run_config

        flags: dict[str, Any] = dict(self.overrides)
        if self.kind == "scenario":
            from tadreamer.experiments.demo import DEMO_CAMERA, demo_config

            camera = {k: self.sim.get(k, v) for k, v in DEMO_CAMERA.items()}
            base: RunConfig = demo_config(
                self.source, observation or out / "observation", out, seed=self.seed or 0, camera=camera
            )
        else:
            base = load_run_config(self.config) if self.config else RunConfig()
            key = {"observation": "folder", "bag": "bag", "frames": "frames"}[self.kind]
            flags[f"observation.{key}"] = Path(self.source)
            if self.measured is not None:
                flags["observation.measured"] = Path(self.measured)
        flags["out"] = out
        flags["observation.instruction"] = self.instruction
        if self.seed is not None:
            flags["imagine.seed"] = self.seed
        return base.with_overrides(**flags)

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["overrides"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in self.overrides.items()}
        return data


@dataclass(frozen=True)
class BatchSpec:
    """A parsed spec: its file, the batch-wide limits and per-run resources, and the runs in order."""

    path: Path
    runs: tuple[RunSpec, ...]
    budget_videos: int | None = None
    max_concurrent_videos: int | None = None
    videos_per_minute: float | None = None
    cpus_per_run: float = 1.0
    gpus_per_run: float | None = None  # None: from each run's reconstruction backend and device

    def gpus_for(self, config: RunConfig, cluster_gpus: float) -> float:
        """GPUs one run declares: ``gpus_per_run`` when given; else 1 for a reconstruction backend
        the registry says wants a GPU (da3, navdreamer) on ``cuda``, or on ``auto`` where the
        cluster has a GPU; else 0."""
        if self.gpus_per_run is not None:
            return self.gpus_per_run
        from tadreamer.backends.registry import backend_spec

        recon = config.reconstruct
        if not backend_spec("recon", recon.backend, "reconstruct.backend").gpu:
            return 0.0
        device = recon.device.lower()
        if device.startswith("cuda"):
            return 1.0
        return 1.0 if device == "auto" and cluster_gpus >= 1 else 0.0


def load_spec(path: str | Path) -> BatchSpec:
    """Read and check a batch spec; every run's config is built and validated, and every file it
    names must exist, before anything runs (errors name the spec file and the key)."""
    p = Path(path)
    data = read_toml(p, "batch spec")
    for key, value in data.items():
        if key not in ("batch", "defaults", "runs", "product"):
            raise ConfigError(
                f"{p}: unknown table [{key}]; known: [batch], [defaults], [[runs]], [[product]]"
            )
        if key in ("batch", "defaults") and not isinstance(value, dict):
            raise ConfigError(f"{p}: [{key}] must be a table")
        if key in ("runs", "product") and not (
            isinstance(value, list) and all(isinstance(v, dict) for v in value)
        ):
            raise ConfigError(f"{p}: {key} must be an array of tables ([[{key}]])")
    try:
        batch = parse_record(BatchSettings, data.get("batch", {}), "batch")
    except SettingError as exc:
        raise exc.at(p) from None
    defaults = dict(data.get("defaults", {}))
    _known(p, "[defaults]", defaults, _DEFAULT_KEYS)
    base = p.parent
    runs: list[RunSpec] = []
    for i, entry in enumerate(data.get("runs", []), start=1):
        runs += _expand(p, base, f"[[runs]] #{i}", entry, defaults, product=False)
    for i, entry in enumerate(data.get("product", []), start=1):
        runs += _expand(p, base, f"[[product]] #{i}", entry, defaults, product=True)
    if not runs:
        raise ConfigError(f"{p}: lists no runs; add a [[runs]] or [[product]] entry")
    seen: dict[str, int] = {}
    for run in runs:
        seen[run.name] = seen.get(run.name, 0) + 1
    twice = [n for n, k in seen.items() if k > 1]
    if twice:
        raise ConfigError(
            f"{p}: run names repeat ({', '.join(twice)}); every run needs its own folder: "
            "put {seed}, {instruction}, … in the name"
        )
    spec = BatchSpec(
        path=p,
        runs=tuple(runs),
        budget_videos=batch.budget_videos,
        max_concurrent_videos=batch.max_concurrent_videos,
        videos_per_minute=batch.videos_per_minute,
        cpus_per_run=batch.cpus_per_run,
        gpus_per_run=batch.gpus_per_run,
    )
    for run in spec.runs:
        _check_run(p, run)
    return spec


# --------------------------------------------------------------------------- expansion


def _expand(
    path: Path, base: Path, where: str, own: dict[str, Any], defaults: Mapping[str, Any], *, product: bool
) -> list[RunSpec]:
    """The runs of one [[runs]] or [[product]] entry ``own``, under the [defaults]."""
    _known(path, where, own, _RUN_KEYS)
    entry = {**defaults, **own}
    given = [k for k in SOURCES if k in entry]
    if len(given) != 1:
        raise ConfigError(
            f"{path}: {where} needs exactly one source ({', '.join(SOURCES)}); "
            f"got {', '.join(given) or 'none'}"
        )
    kind = given[0]
    name = entry.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{path}: {where} needs a name (the run folder: DIR/runs/NAME)")
    if kind != "frames" and "measured" in entry:
        raise ConfigError(f"{path}: {where}: measured goes with a frames source only")
    if kind == "frames" and "measured" not in entry:
        raise ConfigError(f"{path}: {where}: a frames source needs measured (the metric cloud)")
    if kind == "scenario" and "config" in own:
        raise ConfigError(
            f"{path}: {where}: a scenario run is the demo's config; change it with overrides, not config"
        )
    if kind != "scenario" and "sim" in own:
        raise ConfigError(f"{path}: {where}: sim applies to a scenario source only")
    if kind == "scenario":
        entry.pop("config", None)  # [defaults] config is for the runs with a recorded source

    def values(key: str, listed: bool) -> list[Any]:
        if key not in entry:
            return [None]
        value = entry[key]
        if key == "seeds":
            value = value if isinstance(value, list) else [value]
            for s in value:
                if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                    raise ConfigError(f"{path}: {where}: seeds must be integers >= 0, got {s!r}")
            if not value:
                raise ConfigError(f"{path}: {where}: seeds is empty")
            return list(value)
        if listed and isinstance(value, list):
            if not value:
                raise ConfigError(f"{path}: {where}: {key} is an empty list")
            return list(value)
        return [value]

    sources = values(kind, product)
    configs = values("config", product)
    instructions = values("instruction", product)
    overrides = values("overrides", product)
    seeds = values("seeds", False)
    sim = _sim_table(path, where, entry.get("sim", {}))
    template = (
        name if product else (name if "{seed}" in name or "seeds" not in entry else f"{name}-seed{{seed}}")
    )
    for key in _PLACEHOLDER.findall(template):
        if key not in (*SOURCES, "config", "instruction", "overrides", "seed"):
            raise ConfigError(f"{path}: {where}: unknown placeholder {{{key}}} in name {name!r}")
    runs = []
    combos = itertools.product(
        enumerate(sources, 1),
        enumerate(configs, 1),
        enumerate(instructions, 1),
        enumerate(overrides, 1),
        seeds,
    )
    for (_, src), (_, cfg), (ii, text), (oi, table), seed in combos:
        src = _string(path, where, kind, src)
        cfg = None if cfg is None else str(_resolve(base, _string(path, where, "config", cfg)))
        if text is not None and (not isinstance(text, str) or not text.strip()):
            raise ConfigError(f"{path}: {where}: instruction must be a non-empty string, got {text!r}")
        merged = {**_overrides(path, where, base, defaults.get("overrides", {}))}
        if table is not None and table is not defaults.get("overrides"):
            merged.update(_overrides(path, where, base, table))
        fields = {
            kind: src if kind == "scenario" else Path(src).stem or Path(src).name,
            "config": "" if cfg is None else Path(cfg).stem,
            "instruction": ii,
            "overrides": oi,
            "seed": "" if seed is None else seed,
        }
        run_name = _PLACEHOLDER.sub(lambda m, f=fields: str(f.get(m.group(1), m.group(0))), template)
        if not _NAME.match(run_name):
            raise ConfigError(
                f"{path}: {where}: run name {run_name!r} is not a folder name "
                "(letters, digits, '.', '_' and '-'; starting with a letter or digit)"
            )
        measured = entry.get("measured")
        runs.append(
            RunSpec(
                name=run_name,
                kind=kind,
                source=src if kind == "scenario" else str(_resolve(base, src)),
                measured=None
                if measured is None
                else str(_resolve(base, _string(path, where, "measured", measured))),
                instruction=None if text is None else " ".join(text.split()),
                seed=seed,
                config=cfg,
                overrides=merged,
                sim=sim if kind == "scenario" else {},
            )
        )
    return runs


def _check_run(path: Path, run: RunSpec) -> None:
    """Build the run's config now (placeholders for the folders) so a bad key or a missing file is
    reported before the first run starts, naming the run: :meth:`RunConfig.validate` checks every
    section (calibration method and options, robot, backends and their options)."""
    where = f"run {run.name}"
    if run.kind == "scenario":
        from tadreamer.sim.scenarios import list_scenarios

        if run.source not in list_scenarios():
            raise ConfigError(
                f"{path}: {where}: unknown scenario {run.source!r}; "
                f"expected one of: {', '.join(list_scenarios())}"
            )
    else:
        for what, value in ((run.kind, run.source), ("measured", run.measured), ("config", run.config)):
            if value is not None and not Path(value).exists():
                raise InputFileError(value, f"not found ({where}: {what} in {path})")
    try:
        config = run.run_config(Path("/nonexistent-batch-check") / run.name).validate()
    except (ConfigError, TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: {where}: {exc}") from None
    for key, target in (("--robot", config.plan.robot), ("--weights", config.reconstruct.weights)):
        if target is not None and not Path(target).exists():
            raise InputFileError(target, f"not found ({where}: {key} of its config)")


# --------------------------------------------------------------------------- overrides


def _fields() -> dict[str, Any]:
    """Every override key and its type: the run config's settings as dotted names (the schema's)."""
    from tadreamer.imagine.config import SECTION_SCHEMAS, ImagineConfig
    from tadreamer.pipeline import config as cfg
    from tadreamer.schema import keys

    known: dict[str, Any] = {"cache": bool}
    for section, cls in (
        ("observation", cfg.ObservationSettings),
        ("reconstruct", cfg.ReconstructSettings),
        ("calibrate", cfg.CalibrateSettings),
        ("feedback", cfg.FeedbackSettings),
        ("plan", cfg.PlanSettings),
        ("report", cfg.ReportSettings),
        ("imagine", ImagineConfig),
        *((f"imagine.{name}", schema) for name, schema in SECTION_SCHEMAS.items()),
    ):
        known.update({key: hint for key, hint, _ in keys(cls, section)})
    return {k: v for k, v in known.items() if k not in _RESERVED}


def _overrides(path: Path, where: str, base: Path, table: Any) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: {where}: overrides must be a table of run-config keys")
    known = _fields()
    flat: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        for key, item in value.items():
            name = f"{prefix}{key}"
            if name in known:
                flat[name] = _typed(path, where, name, item, known[name], base)
            elif name in _RESERVED:
                what = "seeds" if name == "imagine.seed" else "the run's own keys (source, instruction, name)"
                raise ConfigError(f"{path}: {where}: override {name!r} is set by the batch; use {what}")
            elif isinstance(item, dict) and any(k.startswith(f"{name}.") for k in known):
                walk(f"{name}.", item)
            else:
                hint = (
                    " (keys come only from the environment: set imagine.vlm.key_env)" if "key" in name else ""
                )
                raise ConfigError(f"{path}: {where}: unknown override {name!r}{hint}")

    walk("", table)
    return flat


def _typed(path: Path, where: str, key: str, value: Any, hint: Any, base: Path) -> Any:
    arms = (
        typing.get_args(hint)
        if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union
        else (hint,)
    )
    for arm in arms:
        origin = typing.get_origin(arm) or arm
        if arm is type(None):
            continue
        if origin is bool and isinstance(value, bool):
            return value
        if origin is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if origin is float and isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if origin is str and isinstance(value, str):
            return value
        if origin is Path and isinstance(value, str):
            return _resolve(base, value)
        if origin in (Mapping, dict, typing.Mapping) and isinstance(value, dict):
            return dict(value)
    words = {"bool": "true or false", "int": "an integer", "float": "a number", "str": "a string",
             "Path": "a path", "Mapping": "a table"}  # fmt: skip
    names = " or ".join(
        words.get(n, n)
        for n in dict.fromkeys(getattr(typing.get_origin(a) or a, "__name__", str(a)) for a in arms)
        if n != "NoneType"
    )
    raise ConfigError(f"{path}: {where}: override {key} must be {names}, got {value!r}")


# --------------------------------------------------------------------------- small parts


def _known(path: Path, where: str, table: Mapping[str, Any], keys: Sequence[str]) -> None:
    for key in table:
        if key not in keys:
            raise ConfigError(f"{path}: {where}: {unknown_key(key, keys)}")


def _string(path: Path, where: str, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{path}: {where}: {key} must be a non-empty string, got {value!r}")
    return value


def _resolve(base: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return (p if p.is_absolute() else base / p).absolute()


def _sim_table(path: Path, where: str, table: Any) -> dict[str, Any]:
    """The given keys of a ``sim`` table, checked (:class:`SimSettings`)."""
    try:
        record = parse_record(SimSettings, table, "sim")
    except SettingError as exc:
        raise ConfigError(f"{path}: {where}: {exc}") from None
    return {key: getattr(record, key) for key in table}
