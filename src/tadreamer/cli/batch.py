"""`tadreamer batch`: many runs from one spec, in-process or on Ray (thin layer over
:func:`tadreamer.batch.run_batch`); also the executor options the benchmarks share."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from tadreamer.cli.common import QuietOption, Steps, console, err_console, fail, handle_errors
from tadreamer.errors import ConfigError

if TYPE_CHECKING:
    from tadreamer.batch.runs import RunRecord
    from tadreamer.batch.spec import BatchSpec
    from tadreamer.batch.summary import BatchSummary
    from tadreamer.experiments.executor import Executor

_SUMMARY = "Many runs from one spec (sources × instructions × seeds), in-process or on Ray, with a summary."
_HELP = "\n\n".join(
    [
        _SUMMARY,
        "SPEC is a TOML file listing \\[\\[runs]] (a source: scenario, observation, bag or frames; an "
        "instruction; seeds; a run config and overrides) or \\[\\[product]] entries whose lists expand "
        "into every combination (docs/batch.md; offline example: examples/batch.toml). Each run is a "
        "`tadreamer run` in DIR/runs/NAME; DIR/summary.json and DIR/summary.md gather success, errors, "
        "spend and the time of every stage, written again after every finished run.",
        "Run again with the same DIR, the batch continues: every run folder is resumed by the pipeline's "
        "rules (finished stages with unchanged inputs are skipped). A run that fails is recorded with its "
        "error and the others go on; Ctrl-C keeps every finished run.",
        "Where: in this process with --workers 1 or without the \\[ray] extra; on a local Ray instance "
        "(this machine's CPUs, or --workers N) when it is installed; on a cluster with --ray-address. "
        "--budget-videos and the spec's video rate limits hold for the whole batch, not per worker.",
    ]
)

WorkersOption = Annotated[
    int | None,
    typer.Option(
        "--workers",
        metavar="N",
        min=1,
        help="Processes on a local Ray instance; 1: in this process. Default: this machine's CPUs "
        "with the \\[ray] extra, else 1.",
    ),
]
RayAddressOption = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        metavar="auto|ray://HOST:PORT",
        help="Run on this Ray cluster (`ray start --head` on its head node; docs/batch.md).",
    ),
]
MaxParallelOption = Annotated[
    int | None,
    typer.Option("--max-parallel", metavar="N", min=1, help="At most N tasks at once (Ray)."),
]


def register(app: typer.Typer) -> None:
    """Add ``batch`` to ``app``."""
    app.command("batch", help=_HELP, short_help=_SUMMARY)(batch_command)


def open_executor(
    workers: int | None,
    ray_address: str | None,
    max_parallel: int | None,
    *,
    quiet: bool,
    tasks: int | None = None,
) -> Executor:
    """The executor the flags ask for (``tasks``: how many there are to run; one runs in-process
    unless a flag asks for Ray), said on stderr (unless quiet)."""
    from tadreamer.experiments.executor import make_executor

    executor = make_executor(workers, ray_address, max_parallel, quiet=True, tasks=tasks)
    if not quiet:
        err_console.print(f"running on: {executor.describe()}", markup=False, highlight=False)
    return executor


@handle_errors
def batch_command(
    spec: Annotated[Path, typer.Argument(metavar="SPEC", help="The batch spec (TOML; docs/batch.md).")],
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", metavar="DIR", help="The batch folder (needed but with --list)."),
    ] = None,
    ray_address: RayAddressOption = None,
    workers: WorkersOption = None,
    max_parallel: MaxParallelOption = None,
    budget_videos: Annotated[
        int | None,
        typer.Option(
            "--budget-videos",
            metavar="N",
            min=1,
            help="Videos generated at most by all runs together, those DIR already recorded included "
            "(over the spec's \\[batch] budget_videos).",
        ),
    ] = None,
    list_runs: Annotated[
        bool, typer.Option("--list", help="Print the runs the spec expands into, and exit.")
    ] = False,
    quiet: QuietOption = False,
) -> None:
    from tadreamer.batch import load_spec, run_batch
    from tadreamer.batch.summary import SUMMARY_JSON, SUMMARY_MD

    # 1. the spec, every run's config checked before anything runs
    parsed = load_spec(spec)
    if list_runs:
        _print_runs(parsed)
        return
    if out is None:
        raise ConfigError("--out DIR is needed: the batch folder (DIR/runs/NAME, DIR/summary.md)")
    from tadreamer.io.atomic import ensure_not_input

    ensure_not_input([out / SUMMARY_JSON, out / SUMMARY_MD], [spec])
    # 2. the executor, and the runs with a line each as they finish
    with (
        open_executor(workers, ray_address, max_parallel, quiet=quiet, tasks=len(parsed.runs)) as executor,
        Steps(f"batch of {len(parsed.runs)} runs", len(parsed.runs), quiet=quiet) as steps,
    ):

        def finished(r: RunRecord) -> None:
            error = f": {r.error}" if r.error else ""
            steps.line(f"{r.name}: {r.status}{error} ({r.seconds:.1f} s)")
            steps.advance(1)

        result = run_batch(parsed, out, executor, budget_videos=budget_videos, progress=finished)
    # 3. the table, the files, and a failure line when a run failed
    _print_summary(result)
    console.print(f"summary: {out / SUMMARY_MD} ({SUMMARY_JSON} beside it)", markup=False, highlight=False)
    if result.failed:
        raise fail(
            f"{len(result.failed)} of {len(result.records)} runs did not finish ok; see {out / SUMMARY_MD}"
        )


def _print_runs(spec: BatchSpec) -> None:
    """One line per run: name, source, seed, instruction, overrides (tab-separated, for scripts)."""
    for r in spec.runs:
        source = f"{r.kind}={r.source}" + (f" measured={r.measured}" if r.measured else "")
        seed = "" if r.seed is None else f"seed={r.seed}"
        overrides = " ".join(f"{k}={v}" for k, v in r.overrides.items())
        instruction = "" if r.instruction is None else f"instruction={r.instruction!r}"
        fields = [r.name, source, seed, instruction, overrides]
        typer.echo("\t".join(fields))  # not rich's console: it would expand the tabs


def _print_summary(result: BatchSummary) -> None:
    from rich.table import Table

    from tadreamer.batch.summary import success_text as _success

    simulated = any(r.simulated for r in result.records)
    table = Table(title="tadreamer batch" + (" — SIMULATED runs marked (sim)" if simulated else ""))
    for col in ("run", "status", "success", "videos", "wall (s)"):
        table.add_column(col, justify="left" if col in ("run", "status") else "right")
    for r in result.records:
        table.add_row(
            r.name + (" (sim)" if r.simulated else ""),
            r.status + (f" ({r.attempts} attempts)" if r.attempts > 1 else ""),
            _success(r),
            str(int(r.spend.get("generations", 0))),
            f"{r.seconds:.1f}",
        )
    console.print(table)
    spend = result.spend()
    tokens = int(spend["input_tokens"] + spend["output_tokens"])
    console.print(
        f"{int(spend['generations'])} videos requested, {tokens} VLM tokens; {result.executor}; "
        f"{result.seconds:.1f} s wall for the batch (as in summary.md)",
        markup=False,
        highlight=False,
    )
