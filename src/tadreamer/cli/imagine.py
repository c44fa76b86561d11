"""`tadreamer imagine`: observation + instruction → navigation prompt, judged candidate videos, the
selected video and its mode timeline (thin layer over :func:`tadreamer.imagine.loop.imagine`)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from tadreamer.cli.common import QuietOption, console, err_console, handle_errors, preflight

if TYPE_CHECKING:
    from tadreamer.imagine.config import ConfigFile
    from tadreamer.imagine.loop import ObservationFrame
    from tadreamer.imagine.protocols import VideoGenerator, VisionLanguageModel
    from tadreamer.imagine.records import ImagineEvent, ImagineResult

DEFAULT_VLM_MODEL = "gpt-4o"
DEFAULT_KEY_ENV = "OPENAI_API_KEY"
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".webp")

_SUMMARY = (
    "Imagine the navigation video: VLM navigation prompt, candidate videos judged in rounds, "
    "the selected video and its mode timeline."
)
_HELP = "\n\n".join(
    [
        _SUMMARY,
        "A VLM turns the observation (--image, and the clip in --frames) and --instruction into a "
        "navigation prompt (route, mode, stop); each round generates --candidates videos from the first "
        "frame with distinct seeds, concurrently, and the VLM judges each; the best valid one is selected, "
        "or the violations become a corrective prompt for the next round (up to --max-rounds). Finally the "
        "VLM reads take-off and landing times from the selected video.",
        "OUT gets prompt.json, round-K/candidate-J.mp4 and candidate-J.json (seed, task id, verdict), "
        "selection.json {round, candidate, video, reason}, modes.json {duration_s, segments} and "
        "imagine.json (rounds, fixes, spend, timings, backends). When no video can be selected everything "
        "written stays in OUT and the command exits 1.",
        f"Keys come only from the environment: the VLM's from ${DEFAULT_KEY_ENV} unless --vlm-key-env names "
        "another variable, DashScope's from $DASHSCOPE_API_KEY. Model calls are cached by content "
        "(key never included) under $TADREAMER_CACHE_DIR or ~/.cache/tadreamer; --no-cache bypasses it.",
        "Simulation: --video-backend sim renders candidates of a built-in --scenario (`tadreamer sim list`) "
        "with injected failures; --vlm-backend sim is a scripted judge that reads their ground-truth labels. "
        "With --video-backend sim, no --vlm-backend, no --vlm-base-url and the key variable unset, "
        "the sim VLM is used, and a note on stderr says so. Sim output is labelled simulated everywhere.",
    ]
)


def register(app: typer.Typer) -> None:
    """Add ``imagine`` to ``app``."""
    app.command("imagine", help=_HELP, short_help=_SUMMARY)(imagine_command)


@handle_errors
def imagine_command(
    image: Annotated[
        Path,
        typer.Option(
            "--image",
            metavar="FILE",
            help="First observation frame I_0 (PNG/JPEG): the video model's condition.",
        ),
    ],
    instruction: Annotated[
        str, typer.Option("--instruction", metavar="TEXT", help="The user's instruction, in words.")
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out", "-o", metavar="DIR", help="Output folder (created; must be empty unless --force)."
        ),
    ],
    frames: Annotated[
        Path | None,
        typer.Option(
            "--frames",
            metavar="DIR",
            help="Folder of observation frames (PNG/JPEG, in name order; times from a frames.json beside or "
            "inside it) shown to the VLM. Default: --image alone.",
        ),
    ] = None,
    vlm_backend: Annotated[
        str | None,
        typer.Option(
            "--vlm-backend", metavar="openai|sim", help="VLM backend. Default: openai (see sim below)."
        ),
    ] = None,
    vlm_base_url: Annotated[
        str | None,
        typer.Option(
            "--vlm-base-url",
            metavar="URL",
            help="OpenAI-compatible endpoint (DashScope compatible mode, vLLM, Ollama). Default: OpenAI.",
        ),
    ] = None,
    vlm_model: Annotated[
        str | None,
        typer.Option("--vlm-model", metavar="NAME", help=f"VLM model name. Default: {DEFAULT_VLM_MODEL}."),
    ] = None,
    vlm_key_env: Annotated[
        str | None,
        typer.Option(
            "--vlm-key-env",
            metavar="NAME",
            help=f"Environment variable holding the VLM's API key. Default: {DEFAULT_KEY_ENV}.",
        ),
    ] = None,
    video_backend: Annotated[
        str | None,
        typer.Option(
            "--video-backend",
            metavar="dashscope|diffusers|sim",
            help="Image-to-video backend. Default: dashscope.",
        ),
    ] = None,
    video_base_url: Annotated[
        str | None,
        typer.Option(
            "--video-base-url", metavar="URL", help="DashScope API base URL. Default: the backend's."
        ),
    ] = None,
    video_model: Annotated[
        str | None,
        typer.Option(
            "--video-model",
            metavar="NAME",
            help="Video model (DashScope: wan2.7-i2v by default; diffusers: a local folder).",
        ),
    ] = None,
    candidates: Annotated[
        int | None,
        typer.Option("--candidates", metavar="N", min=1, help="Candidate videos per round. Default: 5."),
    ] = None,
    max_rounds: Annotated[
        int | None,
        typer.Option("--max-rounds", metavar="R", min=1, help="Rounds at most (R_max). Default: 3."),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            "--seed", metavar="S", min=0, help="Root seed; each candidate's seed derives from it. Default: 0."
        ),
    ] = None,
    budget_videos: Annotated[
        int | None,
        typer.Option(
            "--budget-videos",
            metavar="N",
            min=1,
            help="Generate at most N videos in total: a round runs only the candidates the budget still "
            "allows, and none is started past it.",
        ),
    ] = None,
    scenario: Annotated[
        str | None,
        typer.Option("--scenario", metavar="NAME", help="Built-in scenario the sim backends simulate."),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            metavar="FILE",
            help="TOML with \\[imagine] settings, \\[imagine.prompts] overrides, \\[imagine.vlm], "
            "\\[imagine.video], \\[imagine.sim] (docs/imagine.md). Flags win over it.",
        ),
    ] = None,
    no_cache: Annotated[
        bool, typer.Option("--no-cache", help="Call the models even when a cached reply or video exists.")
    ] = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force", help="Write into a non-empty OUT: an earlier run's imagine files there are replaced."
        ),
    ] = False,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue an interrupted run in OUT: finished candidates are kept, submitted tasks "
            "polled (never resubmitted), cut-off downloads fetched again; an OUT that does not exist "
            "starts afresh.",
        ),
    ] = False,
    quiet: QuietOption = False,
) -> None:
    from tadreamer.errors import ConfigError
    from tadreamer.imagine import artifacts
    from tadreamer.imagine.config import read_config_file
    from tadreamer.imagine.loop import imagine

    # 1. Settings: defaults < config file < flags.
    settings = read_config_file(config)
    loop_config = settings.config.replace(
        candidates=candidates, max_rounds=max_rounds, seed=seed, budget_videos=budget_videos
    )
    choice = _choose_backends(
        settings,
        vlm_backend=vlm_backend,
        vlm_base_url=vlm_base_url,
        vlm_model=vlm_model,
        vlm_key_env=vlm_key_env,
        video_backend=video_backend,
        video_base_url=video_base_url,
        video_model=video_model,
        scenario=scenario,
    )
    observation = _observation_frames(frames) if frames is not None else ()
    # 2. The output folder: never over an input, not over files without --force (or --resume).
    if force and resume:
        raise ConfigError("--force replaces OUT's imagine files and --resume continues them; pass one")
    preflight(folders={"--out": out}, inputs={"--image": image, "--frames": frames, "--config": config},
              force=force or resume)  # fmt: skip
    if force:
        artifacts.clear_outputs(out)
    # 3. Backends, then the loop.
    vlm, video = _build_backends(choice, settings, loop_config.duration_s, cache=not no_cache)
    if choice.implied_sim:
        err_console.print(
            f"[bold yellow]note:[/bold yellow] using the sim VLM (a scripted judge that reads ground-truth "
            f"labels, not a model): --video-backend sim without --vlm-base-url, and ${choice.key_env} is "
            "unset. Pass --vlm-backend openai to judge with a real VLM.",
            markup=True,
        )
    with _Progress(quiet=quiet) as progress:
        result = imagine(
            image,
            instruction,
            vlm,
            video,
            out,
            frames=observation,
            config=loop_config,
            prompts=settings.prompts,
            on_event=progress.event,
            resume=resume,
        )
    _print(result, simulated="sim" in (vlm.name, video.name))


# --------------------------------------------------------------------------- backends


@dataclass(frozen=True)
class _Choice:
    vlm: str
    video: str
    vlm_base_url: str | None
    vlm_model: str
    key_env: str
    video_base_url: str | None
    video_model: str | None
    scenario: str | None
    implied_sim: bool


def _choose_backends(settings: ConfigFile, **flags: Any) -> _Choice:
    """Flags over the config's [imagine.vlm]/[imagine.video]/[imagine.sim], checked for coherence."""
    from tadreamer.errors import ConfigError

    vlm_cfg, video_cfg, sim_cfg = settings.section("vlm"), settings.section("video"), settings.section("sim")

    def pick(flag: str, table: Mapping[str, Any], key: str, default: Any = None) -> Any:
        value = flags[flag]
        return value if value is not None else table.get(key, default)

    video = str(pick("video_backend", video_cfg, "backend", "dashscope"))
    vlm_base_url = pick("vlm_base_url", vlm_cfg, "base_url")
    key_env = str(pick("vlm_key_env", vlm_cfg, "key_env", DEFAULT_KEY_ENV))
    vlm = pick("vlm_backend", vlm_cfg, "backend")
    implied = vlm is None and video == "sim" and vlm_base_url is None and not os.environ.get(key_env)
    vlm = "sim" if implied else str(vlm or "openai")
    for kind, name, names in (("--vlm-backend", vlm, ("openai", "sim")), ("--video-backend", video, _VIDEO)):
        if name not in names:
            raise ConfigError(f"{kind} must be one of {', '.join(names)}, not {name!r}")
    scenario = pick("scenario", sim_cfg, "scenario")
    uses_sim = "sim" in (vlm, video)
    if vlm == "sim" and video != "sim":
        raise ConfigError(
            "--vlm-backend sim judges from the ground truth of simulated candidates; "
            "it needs --video-backend sim"
        )
    if uses_sim and not scenario:
        raise ConfigError("the sim backends need --scenario NAME (see `tadreamer sim list`)")
    if scenario and not uses_sim:
        raise ConfigError("--scenario applies only to the sim backends (--video-backend sim)")
    video_model = pick("video_model", video_cfg, "model")
    video_base_url = pick("video_base_url", video_cfg, "base_url")
    if video == "diffusers" and not video_model:
        raise ConfigError("--video-backend diffusers needs --video-model FOLDER (a local diffusers pipeline)")
    if video_base_url and video != "dashscope":
        raise ConfigError("--video-base-url applies to --video-backend dashscope only")
    return _Choice(
        vlm=vlm,
        video=video,
        vlm_base_url=vlm_base_url,
        vlm_model=str(pick("vlm_model", vlm_cfg, "model", DEFAULT_VLM_MODEL)),
        key_env=key_env,
        video_base_url=video_base_url,
        video_model=video_model,
        scenario=scenario,
        implied_sim=implied,
    )


_VIDEO = ("dashscope", "diffusers", "sim")


def _build_backends(
    choice: _Choice, settings: ConfigFile, duration_s: float, *, cache: bool
) -> tuple[VisionLanguageModel, VideoGenerator]:
    """Construct both backends from the registry; real ones are wrapped in the content cache.

    The sim backends are not cached: they cost nothing, are deterministic, and the cache would copy
    a video without the simulation sidecar its judge and the reconstruction read.
    """
    from tadreamer.backends import backend_class

    vlm: Any
    video: Any
    if choice.vlm == "sim":
        vlm = backend_class("vlm", "sim")(choice.scenario)
    else:
        vlm = backend_class("vlm", "openai")(
            choice.vlm_model, choice.vlm_base_url, api_key_env=choice.key_env
        )
    if choice.video == "sim":
        video = backend_class("video", "sim")(choice.scenario, config=_sim_config(settings, duration_s))
    elif choice.video == "diffusers":
        video = backend_class("video", "diffusers")(choice.video_model)
    else:
        kwargs = {"model": choice.video_model} if choice.video_model else {}
        if choice.video_base_url:
            kwargs["base_url"] = choice.video_base_url
        video = backend_class("video", "dashscope")(**kwargs)
    if cache:
        from tadreamer.backends.cache import CachedVideoGenerator, CachedVLM, ModelCache

        store = ModelCache()
        if vlm.name != "sim":
            vlm = CachedVLM(vlm, store)
        if video.name != "sim":
            video = CachedVideoGenerator(video, store)
    return vlm, video


def _sim_config(settings: ConfigFile, duration_s: float) -> Any:
    """The sim video's clip settings from [imagine.sim] (camera size, fps)."""
    from tadreamer.errors import ConfigError
    from tadreamer.sim.camera import CameraConfig
    from tadreamer.sim.imagination import ImaginationConfig

    table = settings.section("sim")
    base = ImaginationConfig()
    try:
        camera = CameraConfig(
            int(table.get("width", base.camera.width)),
            int(table.get("height", base.camera.height)),
            float(table.get("hfov_deg", base.camera.hfov_deg)),
        )
        return ImaginationConfig(camera=camera, fps=float(table.get("fps", base.fps)), duration_s=duration_s)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{settings.path}: [imagine.sim] {exc}") from None


# --------------------------------------------------------------------------- inputs


def _observation_frames(folder: Path) -> tuple[ObservationFrame, ...]:
    """Image files of ``folder`` in name order, with times from frames.json (observation contract)."""
    from tadreamer.errors import InputFileError
    from tadreamer.imagine.loop import ObservationFrame
    from tadreamer.io.atomic import read_json

    if not folder.is_dir():
        raise InputFileError(folder, "frames folder not found" if not folder.exists() else "not a folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise InputFileError(folder, "contains no PNG/JPEG/WebP frames")
    times: dict[str, float] = {}
    for stamps in (folder / "frames.json", folder.parent / "frames.json"):
        if stamps.is_file():
            data = read_json(stamps)
            entries = data.get("frames", []) if isinstance(data, dict) else []
            for entry in entries:
                if isinstance(entry, dict) and "file" in entry and isinstance(entry.get("t"), int | float):
                    times[Path(str(entry["file"])).name] = float(entry["t"])
            break
    return tuple(ObservationFrame(p, times.get(p.name)) for p in files)


# --------------------------------------------------------------------------- output


class _Progress:
    """One line per candidate on stderr while the run goes (nothing when stderr is not a terminal,
    or with --quiet)."""

    def __init__(self, *, quiet: bool = False) -> None:
        self.quiet = quiet
        self._progress: Any = None
        self._tasks: dict[tuple[int, int], Any] = {}

    def __enter__(self) -> _Progress:
        if not self.quiet and err_console.is_terminal:
            from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

            self._progress = Progress(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                BarColumn(bar_width=12),
                TimeElapsedColumn(),
                console=err_console,
                transient=False,
            )
            self._progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def event(self, event: ImagineEvent) -> None:
        p = self._progress
        if p is None:
            return
        if event.kind == "navigation":
            p.console.print(f"navigation prompt: {event.message}", markup=False, highlight=False)
        elif event.kind == "round":
            p.console.print(f"round {event.round}: {event.message}", markup=False, highlight=False)
        elif event.kind in ("generating", "generated", "judged") and event.round and event.candidate:
            key = (event.round, event.candidate)
            name = f"round {key[0]} candidate {key[1]}"
            if event.kind == "generating":
                self._tasks[key] = p.add_task(f"{name}: generating ({event.message})", total=2)
            elif key in self._tasks:
                step = "generated, judging" if event.kind == "generated" else event.message
                p.update(self._tasks[key], advance=1, description=f"{name}: {step}")
        elif event.kind in ("selected", "correction", "modes"):
            p.console.print(f"{event.kind}: {event.message}", markup=False, highlight=False)


def _print(result: ImagineResult, *, simulated: bool) -> None:
    lines = [
        f"wrote {result.out}" + (" (simulated: sim backends, not a model's output)" if simulated else "")
    ]
    lines.append(f"  navigation  {result.navigation.text()}")
    for r in result.rounds:
        fix = f"; fix: {r.prompt.fix}" if r.prompt.fix else ""
        counts: dict[str, int] = {}
        for c in r.candidates:
            for v in c.violations:
                counts[v] = counts.get(v, 0) + 1
        why = ", ".join(f"{v} ×{k}" for v, k in counts.items()) if not r.valid else ""
        why = f" ({why})" if why else ""
        lines.append(f"  round {r.round}     {len(r.valid)}/{len(r.candidates)} valid{why}{fix}")
    sel = result.selection
    lines.append(f"  selected    {sel.video}: {sel.reason}")
    segs = result.timeline.segments
    modes = ", ".join(f"air {a:g}–{'end' if b is None else f'{b:g}'} s" for a, b in segs) or "ground only"
    lines.append(f"  modes       {modes}")
    s = result.spend
    lines.append(
        f"  spend       {s.generations} videos ({s.video_seconds:g} s generated), VLM {s.vlm_calls} calls / "
        f"{s.vlm_requests} requests, {s.input_tokens} tokens in / {s.output_tokens} out, "
        f"{s.cache_hits} cache hits"
    )
    for line in lines:
        console.print(line, highlight=False, markup=False, soft_wrap=True)
