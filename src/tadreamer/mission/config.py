"""The ``[mission]`` table of a run config: horizon, tolerances and limits of the loop.

Parsed here, small and strict (an unknown key or a bad value is one error naming the key), until
the run config's unified schema takes it over::

    [mission]
    loop = "closed"            # or "open": plan once on the first frame and execute it all
    horizon_m = 2.0            # replan after this much path …
    horizon_s = 6.0            # … or this much time, whichever comes first
    check_s = 1.0              # observe this often while executing (new geometry can stop early)
    goal_tolerance_m = 0.5     # the goal is reached this close (horizontally and vertically)
    max_iterations = 30        # stop conditions
    max_robot_s = 300.0
    max_wall_s = 1800.0
    plan_frames = 0            # the planner's map: the voxels seen in the last this many frames (0: all)
    voxel_m = 0.01             # the measured map's voxel and its bound
    max_map_points = 300000
    recalibrate = "warm"       # or "cold": every re-calibration from scratch
    focus_m = 4.0              # a warm re-calibration fits the points this near the route ahead (0: all)
    modes = "strict"           # the planner's mode policy ("repair": fly around blocked legs)
    max_reimaginations = 2     # new imagine rounds from the current frame when the route ahead
                               # cannot be planned or the calibration is voided (0: never)
    refine_goal_m = 3.0        # re-imagine once this close (m, x-y) to the goal, or on arriving
                               # there, to refine it (counts in max_reimaginations; 0: never)
    stall_iterations = 4       # this many iterations in a row no closer along the route:
                               # re-imagine, or stop once the budget is spent (0: never)
    [mission.sim]              # the simulated world `tadreamer mission` runs in
    scenario = "red-box-2"
    seed = 0
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from tadreamer.errors import ConfigError
from tadreamer.io.tomlfile import read_toml

__all__ = ["LOOPS", "MissionConfig", "MissionFile", "load_mission_file"]

LOOPS = ("closed", "open")
RECALIBRATE = ("warm", "cold")
MODES = ("strict", "repair")
#: Keys where 0 means "off" (every other number must be > 0).
ZERO_ALLOWED = ("plan_frames", "focus_m", "max_reimaginations", "refine_goal_m", "stall_iterations")


@dataclass(frozen=True)
class MissionConfig:
    """The loop's settings (see the module docstring for each key's meaning and default)."""

    loop: str = "closed"
    horizon_m: float = 2.0
    horizon_s: float = 6.0
    check_s: float = 1.0
    goal_tolerance_m: float = 0.5
    max_iterations: int = 30
    max_robot_s: float = 300.0
    max_wall_s: float = 1800.0
    plan_frames: int = 0
    voxel_m: float = 0.01
    max_map_points: int = 300_000
    recalibrate: str = "warm"
    focus_m: float = 4.0
    modes: str = "strict"
    max_reimaginations: int = 2
    refine_goal_m: float = 3.0
    stall_iterations: int = 4

    def __post_init__(self) -> None:
        for name, choices in (("loop", LOOPS), ("recalibrate", RECALIBRATE), ("modes", MODES)):
            if getattr(self, name) not in choices:
                raise ConfigError(
                    f"mission.{name}: must be one of {', '.join(choices)}, got {getattr(self, name)!r}"
                )
        for f in fields(self):
            v = getattr(self, f.name)
            low = 0 if f.name in ZERO_ALLOWED else None
            ok = isinstance(v, int | float) and math.isfinite(v) and (v >= 0 if low == 0 else v > 0)
            if f.type in ("float", "int") and not ok:
                what = ">= 0" if low == 0 else "> 0"
                raise ConfigError(f"mission.{f.name}: must be a number {what}, got {v!r}")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "mission") -> MissionConfig:
        """Read the table ``data`` (every key optional); errors name ``where.key``."""
        known = {f.name: f for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in data.items():
            f = known.get(key)
            if f is None:
                raise ConfigError(f"{where}.{key}: unknown key; known: {', '.join(known)}")
            values[key] = _typed(value, str(f.type), f"{where}.{key}")
        try:
            return cls(**values)
        except ConfigError as exc:
            raise ConfigError(str(exc).replace("mission.", f"{where}.", 1)) from None

    def with_overrides(self, **values: Any) -> MissionConfig:
        return replace(self, **{k: v for k, v in values.items() if v is not None})


def _typed(value: Any, kind: str, key: str) -> Any:
    if kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{key}: must be a string, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key}: must be a number, got {value!r}")
    if kind == "int":
        if not float(value).is_integer():
            raise ConfigError(f"{key}: must be an integer, got {value!r}")
        return int(value)
    return float(value)


@dataclass(frozen=True)
class MissionFile:
    """What ``tadreamer mission --config`` reads: the output folder (``[run] out``, relative to the
    file), the loop's settings and the simulated world's scenario and seed (``[mission.sim]``)."""

    out: Path | None
    mission: MissionConfig
    scenario: str
    seed: int


def load_mission_file(path: str | Path) -> MissionFile:
    """Read ``[run] out`` and ``[mission]`` (with ``[mission.sim]``) from a run config; the other
    tables belong to ``tadreamer run`` and are left to it. Errors name the file and the key."""
    p = Path(path)
    data = read_toml(p, "config file", lambda f, msg: ConfigError(f"{f}: {msg}"))
    try:
        run = data.get("run", {})
        if not isinstance(run, dict):
            raise ConfigError("run: must be a table")
        out = run.get("out")
        if out is not None and not isinstance(out, str):
            raise ConfigError(f"run.out: must be a string, got {out!r}")
        table = data.get("mission")
        if table is None:
            raise ConfigError("mission: the file has no [mission] table")
        if not isinstance(table, dict):
            raise ConfigError("mission: must be a table")
        table = dict(table)
        sim = table.pop("sim", {})
        if not isinstance(sim, dict):
            raise ConfigError("mission.sim: must be a table")
        for key in sim:
            if key not in ("scenario", "seed"):
                raise ConfigError(f"mission.sim.{key}: unknown key; known: scenario, seed")
        scenario = sim.get("scenario", "red-box-2")
        if not isinstance(scenario, str):
            raise ConfigError(f"mission.sim.scenario: must be a string, got {scenario!r}")
        seed = _typed(sim.get("seed", 0), "int", "mission.sim.seed")
        if seed < 0:
            raise ConfigError(f"mission.sim.seed: must be >= 0, got {seed}")
        config = MissionConfig.from_dict(table)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    return MissionFile(None if out is None else (p.parent / out), config, scenario, seed)
