"""`tadreamer reconstruct`: selected video → imagined cloud, mode-labelled waypoints, frames.npz, hfov."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from tadreamer.backends.registry import REGISTRY
from tadreamer.cli.common import QuietOption, console, handle_errors, preflight, spinner
from tadreamer.errors import ConfigError, InputFileError, ValidationError

if TYPE_CHECKING:
    from tadreamer.types import ModeTimeline

BACKENDS_HELP = " | ".join(f"{s.name} ({s.summary})" for s in REGISTRY["recon"].values())


def register(app: typer.Typer) -> None:
    """Add ``reconstruct`` to ``app``."""
    app.command("reconstruct")(reconstruct_command)


@handle_errors
def reconstruct_command(
    video: Annotated[Path, typer.Option("--video", help="The selected candidate video (MP4).")],
    modes: Annotated[
        Path,
        typer.Option(
            "--modes",
            help='Mode timeline JSON: {"segments": [{"takeoff_s", "land_s"|null}]}, optional "duration_s".',
        ),
    ],
    out: Annotated[
        Path,
        typer.Option("--out", help="Output folder: imagined.ply, waypoints.json, frames.npz, hfov.json."),
    ],
    backend: Annotated[str, typer.Option("--backend", help=BACKENDS_HELP)] = "da3",
    model: Annotated[
        str | None,
        typer.Option(
            "--model",
            help="DA3 model: da3-small, da3-base, da3-large, da3-giant or nested.",
            show_default="da3-large",
        ),
    ] = None,
    weights: Annotated[
        Path | None,
        typer.Option(
            "--weights",
            help="da3: model.safetensors or its folder (with config.json); navdreamer: a folder with "
            "pi3/ and moge/model.pt. Default: the Hugging Face cache (never downloaded).",
        ),
    ] = None,
    interval: Annotated[float, typer.Option("--interval", help="Frame sampling interval, seconds.")] = 0.5,
    device: Annotated[
        str, typer.Option("--device", help="auto (cuda, mps, cpu) | cpu | cuda | cuda:N | mps.")
    ] = "auto",
    force: Annotated[
        bool, typer.Option("--force", help="Replace a non-empty output folder (never an input).")
    ] = False,
    quiet: QuietOption = False,
) -> None:
    """Reconstruct a video: imagined cloud in 'start', mode-labelled waypoints, frames.npz, hfov.

    Samples the video every --interval seconds (first frame included), reconstructs the frames \
with the backend, fuses them into the first camera's frame and takes the camera centres as \
waypoints, each with the mode of its frame's time in the --modes timeline.
    """
    from tadreamer.backends.registry import backend_spec, build_recon
    from tadreamer.io.atomic import staged_directory
    from tadreamer.io.video import probe_video
    from tadreamer.reconstruct import reconstruct_video, write_reconstruct_outputs

    # 1. Cheap checks first: flags, the video, the timeline (before any model is loaded).
    spec = backend_spec("recon", backend, "--backend")
    if not (interval > 0 and interval < float("inf")):
        raise ConfigError(f"--interval must be > 0 s and finite, got {interval}")
    preflight(
        folders={"--out": out}, inputs={"--video": video, "--modes": modes, "--weights": weights}, force=force
    )
    info = probe_video(video)
    timeline = read_mode_timeline(modes, info.duration_s)
    # 2. The backend, then the stage.
    with spinner(f"loading the {backend} backend …", quiet=quiet):
        reconstructor = build_recon(backend, model=model, weights=weights, device=device)
    with spinner(f"reconstructing {info.path.name} ({backend}) …", quiet=quiet):
        result = reconstruct_video(video, reconstructor, timeline=timeline, interval_s=interval)
    # 3. All four files or none.
    with staged_directory(out) as tmp:
        write_reconstruct_outputs(tmp, result)
    label = " (simulated)" if spec.simulated else ""
    k, (h, w) = len(result.reconstruction), result.reconstruction.depth.shape[1:]
    sequence = " ".join("A" if m.value == "air" else "G" for m in result.waypoints.modes)
    console.print(
        f"[bold]{backend}[/bold]{label}: {k} frames at {w}×{h}, {len(result.cloud)} points, first-frame hfov "
        f"{result.hfov_deg:.1f}°, modes {sequence} → {out}"
    )


def read_mode_timeline(path: Path, duration_s: float) -> ModeTimeline:
    """The mode timeline in ``path`` (the VLM modes reply, or a ModeTimeline dict with duration_s);
    ``duration_s`` (the video's) when the file states none."""
    from tadreamer.io.atomic import read_json
    from tadreamer.types import ModeTimeline

    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("segments"), list):
        raise InputFileError(path, 'expected {"segments": [{"takeoff_s": s, "land_s": s | null}, …]}')
    try:
        for i, seg in enumerate(data["segments"]):
            if not isinstance(seg, dict) or "takeoff_s" not in seg:
                raise ValidationError(f"segment {i} must be an object with a takeoff_s")
        return ModeTimeline.from_dict(data, duration_s=duration_s)
    except (ValidationError, TypeError, ValueError) as exc:
        raise InputFileError(path, str(exc)) from None
