"""``run_pipeline``: observation → imagine → reconstruct → calibrate → plan → report over one run folder.

1. Check the folder (a new run, or ``resume``) and the backend choice (names only; nothing built).
2. Open the run directory: the effective config (secrets redacted), versions and backends in
   ``run.json``.
3. The stages in order (:mod:`.stages`), each skipped when its inputs hash as recorded; the
   reconstruct–calibrate–plan stages run over candidate videos until one is grounded
   (:mod:`.grounding`).
4. Whatever happened (except Ctrl-C): the status, the error, the spend and ``report.html``.

Everything a stage writes is written atomically and recorded as it finishes, so an interrupted or
crashed run keeps every finished artifact, and ``resume`` continues from there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tadreamer._deps import is_available
from tadreamer.errors import InputFileError, MissingDependencyError, TadreamerError
from tadreamer.io.rundir import MANIFEST, RunDirectory
from tadreamer.pipeline.backends import Backends, choose_backends
from tadreamer.pipeline.config import RunConfig
from tadreamer.pipeline.context import RunContext
from tadreamer.pipeline.events import EventSink
from tadreamer.pipeline.grounding import ground_and_plan
from tadreamer.pipeline.stages import run_imagine, run_observation

__all__ = ["PipelineError", "RunResult", "run_pipeline"]

REPORT = "report.html"


class PipelineError(TadreamerError):
    """A run stopped on an error; the message names the stage, the cause and the report.
    ``reason`` is the cause alone, ``root`` the run folder, ``report`` its report (or None)."""

    def __init__(
        self, message: str, *, reason: str = "", root: Path | None = None, report: Path | None = None
    ) -> None:
        super().__init__(message)
        self.reason = reason or message
        self.root = root
        self.report = report


@dataclass(frozen=True)
class RunResult:
    """A finished run: its folder, status, report, whether any backend was simulated, and per stage
    ``(stage, "ran" | "skipped", seconds, detail)``."""

    root: Path
    status: str
    report: Path | None
    simulated: bool
    stages: tuple[tuple[str, str, float | None, str], ...] = ()
    metrics: Mapping[str, Any] = field(default_factory=dict)
    decisions: tuple[Mapping[str, Any], ...] = ()
    outcome: Mapping[str, Any] = field(default_factory=dict)  # run.json "result"
    verdict: Mapping[str, Any] | None = None  # run.json "verdict" (a judge's, on simulated data)


#: A judge of a finished (or failed) run folder against ground truth (the CLI passes the
#: simulator's for a simulated observation; the pipeline never imports it): run.json "verdict".
Judge = Callable[[Path], Mapping[str, Any]]


def run_pipeline(
    config: RunConfig,
    *,
    resume: bool = False,
    on_event: EventSink | None = None,
    backends: Mapping[str, Any] | None = None,
    judge: Judge | None = None,
) -> RunResult:
    """Run (or ``resume``) the whole pipeline into ``config.out``; see the module docstring.

    ``backends`` may hold ready ``vlm``, ``video`` and ``recon`` objects (tests inject them).
    ``judge``: called with the run folder once the stages are done (failed or not); its record is
    run.json's ``verdict`` and the report's.
    Raises :class:`PipelineError` (a TadreamerError) when a stage fails, after the report is written.
    """
    # 1. The folder and the backend choice.
    config.validate()
    assert config.out is not None
    # one absolute root: every path the run records is relative to it, whatever the working folder
    config = dataclasses.replace(config, out=config.out.absolute())
    assert config.out is not None
    _check_folder(config.out, resume)
    if config.report.rerun and not is_available("rerun"):
        raise MissingDependencyError(
            "the Rerun export ([report] rerun, --rerun) needs the rerun-sdk package; install it with: "
            "pip install 'tadreamer[viz]'"
        )
    choice = choose_backends(config)
    parts = Backends(config, choice, **dict(backends or {}))
    # 2. The run directory.
    run = RunDirectory.create(config.out, config.to_dict())
    run.manifest["backends"] = choice.identity()
    run.manifest["simulated"] = choice.simulated
    run.manifest["status"] = "running"
    run.manifest["decisions"] = []
    for key in ("error", "result", "verdict"):
        run.manifest.pop(key, None)
    run.save()
    ctx = RunContext(run, config, parts, on_event)
    status, error, metrics = "failed", None, {}
    # 3. The stages.
    try:
        obs = run_observation(ctx)
        imagined = run_imagine(ctx, obs)
        document, accepted = ground_and_plan(ctx, obs, imagined)
        metrics = dict(document.metrics)
        run.manifest["result"] = {
            "trajectory": "plan/trajectory.json",
            "candidate": accepted.candidate,
            "attempts": len(run.manifest.get("feedback", {}).get("attempts", [])),
            "length_m": metrics.get("length_m"),
            "duration_s": metrics.get("duration_s"),
            "takeoffs": metrics.get("takeoffs"),
        }
        status = "ok"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except TadreamerError as exc:
        error = str(exc)
    finally:
        # 4. Status, spend, report.
        run.manifest["status"] = status
        run.manifest["error"] = error
        run.manifest["backends_used"] = parts.names()
        run.manifest["spend"] = _total_spend(run)
        run.manifest["timings"] = {
            name: entry.get("seconds") for name, entry in run.manifest.get("stages", {}).items()
        }
        if judge is not None and status != "interrupted":
            run.manifest["verdict"] = _verdict(judge, run.root)
        run.save()
        report = _write_report(ctx) if status != "interrupted" and config.report.html else None
        if status == "ok" and config.report.rerun:
            _write_rerun(ctx)
    stages = tuple(_stage_rows(ctx))
    if error is not None:
        where = f"; report: {report}" if report is not None else ""
        raise PipelineError(
            f"run {config.out} failed: {error}{where}", reason=error, root=config.out, report=report
        )
    return RunResult(
        config.out,
        status,
        report,
        parts.simulated or choice.simulated,
        stages,
        metrics,
        tuple(ctx.decisions),
        dict(run.manifest.get("result", {})),
        run.manifest.get("verdict"),
    )


def _verdict(judge: Judge, root: Path) -> dict[str, Any]:
    """The judge's record; a judge that fails says so in the record (the run's outcome stands)."""
    try:
        return dict(judge(root))
    except TadreamerError as exc:
        return {"error": str(exc)}


def _check_folder(out: Path, resume: bool) -> None:
    if out.exists() and not out.is_dir():
        raise InputFileError(out, "exists and is not a folder")
    has_manifest = (out / MANIFEST).is_file()
    if resume:
        if out.exists() and any(out.iterdir()) and not has_manifest:
            raise InputFileError(out, f"is not a run folder (no {MANIFEST}); cannot resume it")
        return
    if out.exists() and any(out.iterdir()):
        hint = "pass --resume to continue that run" if has_manifest else "choose a new folder"
        raise InputFileError(out, f"exists and is not empty; {hint}")


def _total_spend(run: RunDirectory) -> dict[str, Any]:
    total: dict[str, Any] = {}
    for name, entry in run.manifest.get("stages", {}).items():
        if name == "imagine" or name.startswith("feedback/imagine-"):
            for key, value in (entry.get("spend") or {}).items():
                if isinstance(value, int | float):
                    total[key] = total.get(key, 0) + value
    return total


def _stage_rows(ctx: RunContext) -> list[tuple[str, str, float | None, str]]:
    rows = []
    for name, entry in ctx.run.manifest.get("stages", {}).items():
        state = "skipped" if name in ctx.skipped and name not in ctx.ran else entry.get("status", "")
        rows.append(
            (name, "skipped" if state == "skipped" else str(entry.get("status")), entry.get("seconds"), "")
        )
    return rows


def _write_report(ctx: RunContext) -> Path | None:
    """report.html through its stage record (skipped when nothing it shows changed)."""
    from tadreamer.report.html import write_report

    run = ctx.run
    path = run.root / REPORT
    shown = {
        "stages": {
            n: e.get("outputs", {}) for n, e in run.manifest.get("stages", {}).items() if n != "report"
        },
        "decisions": [
            {k: v for k, v in d.items() if k != "replayed"} for d in run.manifest.get("decisions", [])
        ],
        "feedback": run.manifest.get("feedback", {}),
        "status": run.manifest.get("status"),
        "error": run.manifest.get("error"),
        "verdict": run.manifest.get("verdict"),
    }

    def body(outputs: Any) -> Path:
        write_report(run.root, path)
        outputs.reset()
        outputs.add(path)
        return path

    try:
        return ctx.stage("report", {}, shown, body, lambda: path)
    except TadreamerError as exc:  # the run's own outcome stands; say why there is no report
        ctx.emit("failed", "report", str(exc))
        return None


def _write_rerun(ctx: RunContext) -> None:
    """run.rrd through its stage record: skipped when the files it shows are unchanged."""
    from tadreamer.report.rerun import write_rerun

    run = ctx.run
    path = run.root / "run.rrd"
    shown = {
        n: e.get("outputs", {})
        for n, e in run.manifest.get("stages", {}).items()
        if n in ("observation", "reconstruct", "calibrate", "plan")
    }

    def body(outputs: Any) -> Path:
        write_rerun(run.root, path)
        outputs.reset()
        outputs.add(path)
        return path

    ctx.stage("rerun", {}, shown, body, lambda: path)
