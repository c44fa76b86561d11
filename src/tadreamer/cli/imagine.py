"""`tadreamer imagine`: observation + instruction → navigation prompt, judged candidate videos, the
selected video and its mode timeline (thin layer over :func:`tadreamer.imagine.loop.imagine`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from tadreamer.backends.registry import DEFAULT_KEY_ENV, DEFAULT_VLM_MODEL
from tadreamer.cli.common import QuietOption, console, err_console, handle_errors, preflight

if TYPE_CHECKING:
    from tadreamer.backends.registry import BackendChoice
    from tadreamer.imagine.config import ConfigFile
    from tadreamer.imagine.loop import ObservationFrame
    from tadreamer.imagine.records import ImagineEvent, ImagineResult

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
            "polled (never resubmitted; a submit whose reply was lost is looked up in DashScope's task "
            "list), cut-off downloads fetched again; an OUT that does not exist "
            "starts afresh.",
        ),
    ] = False,
    quiet: QuietOption = False,
) -> None:
    from tadreamer.errors import ConfigError
    from tadreamer.imagine import artifacts
    from tadreamer.imagine.config import read_config_file
    from tadreamer.imagine.loop import imagine

    # 1. Settings: defaults < config file < flags; the backends checked by the registry.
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
    from tadreamer.backends.registry import build_video, build_vlm

    vlm = build_vlm(choice, cache=not no_cache)
    video = build_video(choice, loop_config.duration_s, cache=not no_cache)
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
    _print(result, simulated=choice.simulated)


# --------------------------------------------------------------------------- backends


def _choose_backends(settings: ConfigFile, **flags: Any) -> BackendChoice:
    """Flags over the config's [imagine.vlm]/[imagine.video]/[imagine.sim], checked by the backend
    registry (:func:`tadreamer.backends.registry.choose`). Each flag is the schema's setting of the
    same name (``--vlm-model`` is ``imagine.vlm.model``); an error names the flag when a flag gave
    the value, else the config file and the key."""
    from tadreamer.backends.registry import choose
    from tadreamer.imagine.config import SECTION_SCHEMAS
    from tadreamer.schema import SettingError, keys

    by_flag = {
        f.metadata["flag"]: key
        for name, cls in SECTION_SCHEMAS.items()
        for key, _, f in keys(cls, f"imagine.{name}")
        if f.metadata.get("flag")
    }
    tables: dict[str, dict[str, Any]] = {name: dict(settings.section(name)) for name in SECTION_SCHEMAS}
    given: dict[str, str] = {}
    for param, value in flags.items():
        flag = "--" + param.replace("_", "-")
        key = by_flag[flag]
        if value is not None:
            _, section, name = key.split(".")
            tables[section][name] = value
            given[key] = flag
    try:
        return choose(tables["vlm"], tables["video"], tables["sim"], uses_recon=False)
    except SettingError as exc:
        if exc.key in given:
            raise SettingError(given[exc.key], exc.problem) from None
        raise exc.at(settings.path) from None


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
