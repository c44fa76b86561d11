"""`tadreamer run`: the whole pipeline over one run folder (thin layer over
:func:`tadreamer.pipeline.run_pipeline`); also the progress display and summary `demo` shares."""

from __future__ import annotations

import inspect
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from tadreamer.cli.common import console, err_console, handle_errors

if TYPE_CHECKING:
    from tadreamer.pipeline import PipelineEvent, RunConfig, RunResult

_SUMMARY = "Run the whole pipeline: observation → imagine → reconstruct → calibrate → plan → report."
_HELP = "\n\n".join(
    [
        _SUMMARY,
        "Settings come from --config (a TOML with \\[run], \\[observation], \\[imagine], \\[reconstruct], "
        "\\[calibrate], \\[feedback], \\[plan], \\[report]: docs/pipeline.md); flags override it. The whole "
        "config (every section, the backends and their options) is checked before any stage runs; "
        "--check does only that and prints it resolved. The effective config is saved in OUT/run.json "
        "(secrets redacted); --show-config prints it on stderr.",
        "The observation is an observation folder (--observation DIR, from `tadreamer extract` or "
        "`tadreamer sim render`), a ROS bag (--bag FILE, extracted into OUT/observation) or a folder of "
        "images with a measured cloud (--frames DIR --measured CLOUD).",
        "OUT gets observation/, imagine/, reconstruct/, calibrate/, plan/ (trajectory.json, "
        "trajectory.csv), feedback/ (rejected attempts), report.html and run.json (config, versions, "
        "backends, per-stage status, seconds and input/output hashes, spend, decisions).",
        "Geometric feedback: a selected video whose calibration must not be used (low overlap, scales at "
        "their bounds, a high residual, an unobservable axis the route needs) is rejected and the next "
        "valid candidate is taken, else a corrective imagine round runs; a leg the planner cannot plan is "
        "named. Every decision is in run.json and the report.",
        "--resume continues a run in OUT: a stage whose outputs are intact and whose inputs hash as "
        "recorded is skipped; a changed input re-runs that stage and those after it. A file in OUT "
        "changed since the run wrote it stops the run with its path. Keys come only from the environment.",
    ]
)


def register(app: typer.Typer) -> None:
    """Add ``run`` to ``app``."""
    app.command("run", help=_HELP, short_help=_SUMMARY)(handle_errors(_with_setting_flags(run_command)))


def run_command(
    config: Path | None = None,
    resume: bool = False,
    check: bool = False,
    quiet: bool = False,
    show_config: bool = False,
    **flags: Any,
) -> None:
    """The run: the config file, the flags over it (dotted keys: :func:`run_flags`), then either
    the check (``--check``: print the resolved config, exit 0) or the pipeline."""
    from tadreamer.pipeline import load_run_config
    from tadreamer.pipeline.config import run_flags
    from tadreamer.schema import SettingError

    overrides: dict[str, Any] = {}
    for flag in run_flags():
        value = flags.get(flag.param)
        if flag.switch:
            value = (not flag.default) if value else None
        overrides[flag.key] = value
    settings = load_run_config(config).with_overrides(**overrides)
    given = {
        f.key if "." in f.key else f"run.{f.key}": f.names[0]
        for f in run_flags()
        if overrides[f.key] is not None
    }
    try:
        settings.validate()  # before anything is written; a value a flag gave names the flag
    except SettingError as exc:
        raise (SettingError(given[exc.key], exc.problem) if exc.key in given else exc) from None
    if check:
        check_run(settings)
        return
    result = execute(settings, resume=resume, quiet=quiet, show_config=show_config)
    print_summary(result)


def _with_setting_flags(func: Callable[..., None]) -> Callable[..., None]:
    """``func`` with one typer option per run-config setting that declares a flag (the schema's,
    :func:`tadreamer.pipeline.config.run_flags`), after its own options: typer reads the
    signature, so no flag is written twice."""
    from tadreamer.backends.registry import names
    from tadreamer.pipeline.config import run_flags

    own = [
        _option("config", Path | None, None, "--config", "-c", metavar="FILE",
                help="Run config TOML (docs/pipeline.md)."),
        _option("resume", bool, False, "--resume",
                help="Continue the run in OUT, skipping stages whose inputs are unchanged."),
        _option("check", bool, False, "--check",
                help="Validate the whole config (every section, the backends), print it resolved, "
                "run no stage; exit 0 or 1."),
        _option("quiet", bool, False, "--quiet", "-q", help="No progress on stderr."),
        _option("show_config", bool, False, "--show-config",
                help="Print the effective config on stderr (it is in run.json)."),
    ]  # fmt: skip
    generated = []
    for flag in run_flags():
        metavar = flag.metavar
        if metavar and metavar.startswith("{"):  # a backend kind: its registered names
            metavar = "|".join(names(metavar.strip("{}")))
        if flag.switch:
            generated.append(_option(flag.param, bool, False, *flag.names, help=flag.help))
        else:
            opts: dict[str, Any] = {"metavar": metavar, "help": flag.help}
            if flag.kind is int and flag.minimum is not None:
                opts["min"] = int(flag.minimum)
            generated.append(_option(flag.param, flag.kind | None, None, *flag.names, **opts))

    def command(**kwargs: Any) -> None:
        func(**kwargs)

    command.__signature__ = inspect.Signature([*own, *generated])  # type: ignore[attr-defined]
    command.__doc__ = func.__doc__
    return command


def _option(name: str, kind: Any, default: Any, *decls: str, **info: Any) -> inspect.Parameter:
    return inspect.Parameter(
        name, inspect.Parameter.KEYWORD_ONLY, default=default,
        annotation=Annotated[kind, typer.Option(*decls, **info)],
    )  # fmt: skip


def check_run(settings: RunConfig) -> None:
    """``run --check``: the whole config validated as a run would (every section, the backends,
    the files it names), printed resolved on stdout; nothing is written, no stage runs."""
    from tadreamer.io.rundir import redact
    from tadreamer.pipeline.backends import choose_backends

    settings.validate()
    check_sources(settings)
    choice = choose_backends(settings)
    data = {**redact(settings.to_dict()), "backends": choice.identity()}
    typer.echo(json.dumps(data, indent=2, default=str))
    simulated = " (simulated backends)" if choice.simulated else ""
    err_console.print(f"config ok{simulated}: no stage was run", markup=False, highlight=False)


# --------------------------------------------------------------------------- shared with `demo`


def execute(settings: RunConfig, *, resume: bool, quiet: bool, show_config: bool = False) -> RunResult:
    """Print the effective config (with ``show_config``), run with progress on a terminal (unless
    quiet), judge a simulated observation against its truth, return the result; a failed run is
    two lines on stderr and exit 1 (the details are in run.json and the report)."""
    from tadreamer.cli.outcome import stop_on_failure
    from tadreamer.experiments.verdict import sim_judge
    from tadreamer.io.rundir import redact
    from tadreamer.pipeline import PipelineError, run_pipeline
    from tadreamer.pipeline.backends import choose_backends

    settings.validate()
    check_sources(settings)
    choice = choose_backends(settings)
    if show_config:
        text = json.dumps(redact(settings.to_dict()), indent=2, default=str)
        err_console.print(f"effective config:\n{text}", markup=False, highlight=False)
    if not quiet and choice.implied_sim_vlm:
        err_console.print(
            "[bold yellow]note:[/bold yellow] the sim VLM (a scripted judge reading ground-truth "
            f"labels) is used: sim video, no VLM endpoint, ${choice.key_env} unset.",
            markup=True,
        )
    judge = sim_judge(settings.observation.folder)
    try:
        with Progress(enabled=not quiet) as progress:
            return run_pipeline(settings, resume=resume, on_event=progress.event, judge=judge)
    except PipelineError as exc:
        raise stop_on_failure(exc) from None


#: The flag of each observation path, for the message when one is missing.
_SOURCE_FLAGS = {"folder": "--observation", "bag": "--bag", "frames": "--frames", "measured": "--measured",
                 "camera": "[observation] camera", "extrinsics": "[observation] extrinsics",
                 "world": "[observation] world"}  # fmt: skip


def check_sources(settings: RunConfig) -> None:
    """Every input path the run names exists, before the run folder is made (a missing one is one
    line naming its option, and nothing is written)."""
    from tadreamer.errors import InputFileError

    named = {flag: getattr(settings.observation, key) for key, flag in _SOURCE_FLAGS.items()}
    named["--robot"] = settings.plan.robot
    named["--weights"] = settings.reconstruct.weights
    for flag, path in named.items():
        if path is not None and not Path(path).exists():
            raise InputFileError(path, f"not found ({flag})")
    if settings.out is not None:
        from tadreamer.io.atomic import check_output_location

        check_output_location(settings.out, "--out")  # not below a file, a folder we may write in


class Progress:
    """A line per stage and per candidate on stderr while the run goes (nothing when stderr is
    not a terminal, or when disabled)."""

    def __init__(self, *, enabled: bool = True) -> None:
        self.enabled = enabled and err_console.is_terminal
        self._progress: Any = None
        self._stages: dict[str, Any] = {}
        self._candidates: dict[tuple[str, int, int], Any] = {}

    def __enter__(self) -> Progress:
        if self.enabled:
            from rich.progress import BarColumn, SpinnerColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as RichProgress

            self._progress = RichProgress(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                BarColumn(bar_width=10),
                TimeElapsedColumn(),
                console=err_console,
                transient=False,
            )
            self._progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def event(self, event: PipelineEvent) -> None:
        p = self._progress
        if p is None:
            return
        stage = event.stage
        if event.kind == "start":
            self._stages[stage] = p.add_task(f"{stage}: running", total=1)
        elif event.kind in ("done", "skip", "failed") and stage in self._stages:
            label = {"done": "done", "skip": "skipped (unchanged)", "failed": "FAILED"}[event.kind]
            p.update(self._stages.pop(stage), completed=1, description=f"{stage}: {label} {event.message}")
        elif event.kind == "skip":
            p.add_task(f"{stage}: skipped (unchanged)", total=1, completed=1)
        elif event.kind == "decision":  # one line: the whole reason is in run.json and the report
            line, width = f"decision: {' '.join(event.message.split())}", max(40, p.console.width - 1)
            p.console.print(line if len(line) <= width else line[: width - 2] + " …", markup=False)
        elif event.kind == "imagine" and event.imagine is not None:
            e = event.imagine
            if e.kind in ("generating", "generated", "judged") and e.round and e.candidate:
                key = (stage, e.round, e.candidate)
                name = f"  round {e.round} candidate {e.candidate}"
                if e.kind == "generating":
                    self._candidates[key] = p.add_task(f"{name}: generating ({e.message})", total=2)
                elif key in self._candidates:
                    step = "generated, judging" if e.kind == "generated" else e.message
                    p.update(self._candidates[key], advance=1, description=f"{name}: {step}")
            elif e.kind in ("navigation", "round", "selected", "correction", "modes"):
                p.console.print(f"  {e.kind}: {e.message}", markup=False, highlight=False)


def print_summary(result: RunResult) -> None:
    """The stage table, the result and the report's path (stdout)."""
    from rich.table import Table

    title = "tadreamer run" + (" — SIMULATED" if result.simulated else "")
    table = Table(title=title)
    for col, justify in (("stage", "left"), ("status", "left"), ("seconds", "right")):
        table.add_column(col, justify=justify)  # type: ignore[arg-type]
    for name, status, seconds, _ in result.stages:  # a skipped stage took no time now
        table.add_row(name, status, "" if seconds is None or status == "skipped" else f"{seconds:.1f}")
    console.print(table)
    m = result.metrics
    chosen = result.outcome.get("candidate")
    if chosen:
        tried = result.outcome.get("attempts", 1)
        console.print(
            f"video: {chosen} (attempt {tried} of geometric feedback)", markup=False, highlight=False
        )
    if m:
        console.print(
            f"trajectory: {m.get('length_m', 0):.1f} m, {m.get('duration_s', 0):.1f} s, "
            f"{m.get('takeoffs', 0)} take-off(s) → {result.root / 'plan' / 'trajectory.json'}",
            markup=False,
            highlight=False,
        )
    from tadreamer.cli.outcome import short_reason

    counts: dict[str, int] = {}
    for d in result.decisions:  # one line in all; the full reasons are in run.json and the report
        if d.get("decision") != "accepted":
            counts[str(d.get("decision"))] = counts.get(str(d.get("decision")), 0) + 1
    if counts:
        listed = ", ".join(f"{n} {kind}" for kind, n in counts.items())
        console.print(f"decisions: {listed} (run.json, report)", markup=False, highlight=False)
    for d in result.decisions:  # a doubt is shown as one
        if d.get("decision") == "accepted-with-doubts":
            head = f"accepted with doubts: {d.get('candidate')}: "
            reason = short_reason(str(d.get("reason")), max(40, console.width - len(head)))
            console.print(head + reason, style="yellow", markup=False, highlight=False)
    if result.report is not None:
        console.print(f"report: {result.report}", markup=False, highlight=False)
    if result.simulated:
        console.print("simulated: sim backends and/or a simulated observation, not a model's output")
    from tadreamer.cli.outcome import print_verdict

    print_verdict(result.verdict)
