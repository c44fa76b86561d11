"""The loop's settings (:class:`ImagineConfig`) and the ``[imagine]`` tables of a TOML config file.

A config file may hold, all optional::

    [imagine]              # ImagineConfig fields: candidates, max_rounds, seed, budget_videos,
    candidates = 5         #   duration_s, resolution, prompt_limit, frame_interval_s,
                           #   max_frames, observation_frames
    [imagine.prompts]      # prompt overrides (tadreamer.imagine.prompt_set)
    [imagine.vlm]          # backend, base_url, model, key_env; [imagine.vlm.options] the backend's own
    [imagine.video]        # backend, base_url, model; [imagine.video.options] the backend's own
    [imagine.sim]          # scenario, width, height, hfov_deg, fps (the sim backends)

Every table is a schema (:mod:`tadreamer.schema`); the backend names and their options are checked
by the backend registry where the backends are chosen (docs/backends.md).

Keys themselves never go in a file: only the *name* of the environment variable holding one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tadreamer.imagine.prompt_set import PromptSet
from tadreamer.imagine.video_prompt import DEFAULT_PROMPT_LIMIT
from tadreamer.io.tomlfile import read_toml
from tadreamer.schema import SettingError, parse_record, setting, unknown_key

__all__ = ["BACKEND_SECTIONS", "ConfigFile", "ImagineConfig", "imagine_from_table", "read_config_file"]


@dataclass(frozen=True)
class VlmSection:
    """``[imagine.vlm]``: which VLM backend (the backend registry's names) and how to reach it."""

    backend: str | None = setting(None, "VLM backend.", flag="--vlm-backend", metavar="{vlm}")
    model: str | None = setting(None, "VLM model.", flag="--vlm-model", metavar="NAME")
    base_url: str | None = setting(None, "OpenAI-compatible endpoint.", flag="--vlm-base-url", metavar="URL")
    key_env: str | None = setting(
        None, "Environment variable with the VLM's key.", flag="--vlm-key-env", metavar="NAME"
    )
    options: Mapping[str, Any] = setting(help="the backend's own settings (docs/backends.md)", factory=dict)


@dataclass(frozen=True)
class VideoSection:
    """``[imagine.video]``: which image-to-video backend, its model and endpoint."""

    backend: str | None = setting(None, "Video backend.", flag="--video-backend", metavar="{video}")
    model: str | None = setting(None, "Video model.", flag="--video-model", metavar="NAME")
    base_url: str | None = setting(None, "Video service endpoint.", flag="--video-base-url", metavar="URL")
    options: Mapping[str, Any] = setting(help="the backend's own settings (docs/backends.md)", factory=dict)


@dataclass(frozen=True)
class SimSection:
    """``[imagine.sim]``: the scenario the sim backends simulate and the sim video's camera."""

    scenario: str | None = setting(
        None, "The scenario the sim backends simulate.", flag="--scenario", metavar="NAME"
    )
    width: int | None = setting(None, "sim video width (px)", minimum=1)
    height: int | None = setting(None, "sim video height (px)", minimum=1)
    hfov_deg: float | None = setting(None, "sim camera hfov (°)", minimum=0.0, strict=True, maximum=179.0)
    fps: float | None = setting(None, "sim video frame rate", minimum=0.0, strict=True)


#: The backend tables of ``[imagine]`` and their schemas.
SECTION_SCHEMAS: dict[str, type[Any]] = {"vlm": VlmSection, "video": VideoSection, "sim": SimSection}
#: Sections the CLI reads and the keys each accepts.
BACKEND_SECTIONS: dict[str, tuple[str, ...]] = {
    name: tuple(f.name for f in dataclasses.fields(cls)) for name, cls in SECTION_SCHEMAS.items()
}


@dataclass(frozen=True)
class ImagineConfig:
    """How many candidates and rounds, the seed, the budget, and what each generation asks for.

    ``candidates`` n per round (paper: 5) and ``max_rounds`` R_max (paper: 3). ``seed`` is the run's
    root seed: candidate j of round r gets its own seed from ``SeedSequence(seed, spawn_key=(r, j))``.
    ``budget_videos``: at most this many generations in the whole run (None: no limit); a round
    that would exceed it runs only the candidates the budget still allows. ``duration_s`` and
    ``resolution`` go to the video model; ``prompt_limit`` bounds the video prompt (Wan: 800).
    The VLM sees videos as frames every ``frame_interval_s`` (paper: 0.5 s), at most
    ``max_frames`` of them, and at most ``observation_frames`` frames of the observation clip.
    """

    candidates: int = setting(5, "Candidates per round.", minimum=1, flag="--candidates", metavar="N")
    max_rounds: int = setting(3, "Rounds at most.", minimum=1, flag="--max-rounds", metavar="R")
    seed: int = setting(0, "Root seed of the imagine stage.", minimum=0, flag="--seed", metavar="S")
    budget_videos: int | None = setting(
        None, "Videos generated at most.", minimum=1, flag="--budget-videos", metavar="N"
    )
    duration_s: float = 5.0
    resolution: str = "720P"
    prompt_limit: int = DEFAULT_PROMPT_LIMIT
    frame_interval_s: float = 0.5
    max_frames: int = 16
    observation_frames: int = 8

    def __post_init__(self) -> None:
        checks = [
            (self.candidates >= 1, "candidates", "must be >= 1"),
            (self.max_rounds >= 1, "max_rounds", "must be >= 1"),
            (0 <= self.seed < 2**63, "seed", "must be in [0, 2^63)"),
            (self.budget_videos is None or self.budget_videos >= 1, "budget_videos", "must be >= 1"),
            (math.isfinite(self.duration_s) and self.duration_s > 0, "duration_s", "must be > 0"),
            (bool(self.resolution), "resolution", "must not be empty"),
            (self.prompt_limit >= 200, "prompt_limit", "must be >= 200"),
            (
                math.isfinite(self.frame_interval_s) and self.frame_interval_s > 0,
                "frame_interval_s",
                "must be > 0",
            ),
            (self.max_frames >= 2, "max_frames", "must be >= 2"),
            (self.observation_frames >= 1, "observation_frames", "must be >= 1"),
        ]
        for ok, name, problem in checks:
            if not ok:
                raise SettingError(f"imagine.{name}", f"{problem}, but got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> ImagineConfig:
        """A copy with the given fields changed; None values are ignored (flags left unset)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


@dataclass(frozen=True)
class ConfigFile:
    """What a config file says: loop settings, prompts, and the raw backend tables."""

    path: Path | None
    config: ImagineConfig = field(default_factory=ImagineConfig)
    prompts: PromptSet = field(default_factory=PromptSet.default)
    sections: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def section(self, name: str) -> Mapping[str, Any]:
        return self.sections.get(name, {})


def read_config_file(path: str | Path | None) -> ConfigFile:
    """Parse a TOML config's ``[imagine]`` tables (None: the defaults). Unknown keys, wrong types
    and values out of range are one error naming the file and the dotted key."""
    if path is None:
        return ConfigFile(None)
    p = Path(path)
    return imagine_from_table(read_toml(p, "config file").get("imagine", {}), p)


def imagine_from_table(table: Any, path: Path) -> ConfigFile:
    """The ``[imagine]`` table of the config file ``path`` (already read)."""
    try:
        if not isinstance(table, dict):
            raise SettingError("imagine", "must be a table")
        fields = {f.name for f in dataclasses.fields(ImagineConfig)}
        settings: dict[str, Any] = {}
        sections: dict[str, dict[str, Any]] = {}
        prompts = PromptSet.default()
        for key, value in table.items():
            if key == "prompts":
                if not isinstance(value, dict):
                    raise SettingError("imagine.prompts", "must be a table")
                prompts = prompts.with_overrides(value, config_file=path)
            elif key in SECTION_SCHEMAS:
                parse_record(SECTION_SCHEMAS[key], value, f"imagine.{key}")  # types and ranges
                sections[key] = dict(value)
            elif key in fields:
                settings[key] = value
            else:
                raise unknown_key(f"imagine.{key}", [*fields, "prompts", *SECTION_SCHEMAS])
        config = parse_record(ImagineConfig, settings, "imagine")
    except SettingError as exc:
        raise exc.at(path) from None
    return ConfigFile(path, config, prompts, sections)
