"""``run_batch``: every run of a spec into DIR/runs/NAME through one executor, and the summary.

1. Check DIR: new, empty, or a batch folder from an earlier invocation (``batch.json``): then the
   batch continues, and each run folder is resumed by the pipeline's own rules (a finished run's
   stages are all skipped; a changed spec re-runs what it changed).
2. The batch's shared quota (``--budget-videos`` less the generations the runs in DIR already
   recorded, the remote video rate limit): one actor on Ray, one object here.
3. One task per run (its declared CPUs and GPUs), results in spec order; after each finished run
   DIR/summary.json and DIR/summary.md are written again (atomically).
4. Ctrl-C stops the batch: the runs in flight are cancelled (their stages stop as a Ctrl-C stops
   ``tadreamer run``: everything finished stays), the summary says which finished, and the
   KeyboardInterrupt goes on to the caller.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tadreamer.batch.quota import QuotaLimits, VideoQuota
from tadreamer.batch.runs import RUNS, RunRecord, execute_run
from tadreamer.batch.spec import BatchSpec
from tadreamer.batch.summary import BatchSummary, pending, write_summary
from tadreamer.errors import InputFileError

if TYPE_CHECKING:
    from tadreamer.experiments.executor import Executor, Outcome

__all__ = ["MARKER", "run_batch"]

#: The batch folder's own record: which spec, which runs, each invocation.
MARKER = "batch.json"


def run_batch(
    spec: BatchSpec,
    out: str | Path,
    executor: Executor | None = None,
    *,
    budget_videos: int | None = None,
    progress: Callable[[RunRecord], None] | None = None,
) -> BatchSummary:
    """Run (or continue) the batch ``spec`` into ``out`` (see the module docstring).

    ``budget_videos`` overrides the spec's ``[batch] budget_videos``; ``progress`` gets each
    record as its run finishes. Returns the summary (also in DIR/summary.json and summary.md).
    """
    from tadreamer.experiments.executor import Resources, SerialExecutor, Task

    root = Path(out).absolute()
    executor = executor or SerialExecutor()
    # 1. The folder.
    _check_folder(root)
    (root / RUNS).mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    _write_marker(root, spec, executor, stamp)
    # 2. The shared quota.
    limits = QuotaLimits(
        budget_videos=budget_videos if budget_videos is not None else spec.budget_videos,
        max_concurrent_videos=spec.max_concurrent_videos,
        videos_per_minute=spec.videos_per_minute,
    )
    spent = recorded_generations(root) if limits.budget_videos is not None else 0
    quota = executor.shared(VideoQuota, limits, spent)
    # 3. A task per run.
    gpus = executor.gpus()
    tasks = [
        Task(
            execute_run,
            (run, str(root), quota, limits.budget_videos),
            name=run.name,
            resources=Resources(cpus=spec.cpus_per_run, gpus=spec.gpus_for(run.run_config(root), gpus)),
        )
        for run in spec.runs
    ]
    records = list(pending([r.name for r in spec.runs]))
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    started = time.perf_counter()

    def summary(finished: bool = False) -> BatchSummary:
        stats: dict[str, Any] = {}
        with contextlib.suppress(Exception):  # a lost actor must not lose the summary
            stats = dict(quota.stats())
        return BatchSummary(
            spec=str(spec.path),
            executor=executor.describe(),
            started_utc=stamp,
            machine=_machine(),
            load=tuple(load),  # type: ignore[arg-type]
            records=tuple(records),
            seconds=time.perf_counter() - started,
            quota=stats,
            finished=finished,
        )

    def done(outcome: Outcome[RunRecord]) -> None:
        record = _from_outcome(outcome, spec.runs[outcome.index].name)
        if not outcome.ok:
            with contextlib.suppress(Exception):
                quota.end(record.name)  # a run lost twice held its slots till now
        records[outcome.index] = record
        write_summary(root, summary())
        if progress is not None:
            progress(record)

    write_summary(root, summary())
    complete = False
    try:
        executor.run(tasks, on_result=done)
        complete = True
    finally:
        final = summary(finished=complete)
        write_summary(root, final)
    return final


def recorded_generations(root: Path) -> int:
    """Generations the run folders in ``root``/runs already recorded (run.json ``spend``): what
    earlier invocations of the batch requested, counted against its budget."""
    total = 0
    for manifest in sorted((root / RUNS).glob("*/run.json")):
        with contextlib.suppress(OSError, ValueError, TypeError):
            total += int(
                json.loads(manifest.read_text(encoding="utf-8")).get("spend", {}).get("generations", 0)
            )
    return total


def _from_outcome(outcome: Outcome[RunRecord], name: str) -> RunRecord:
    if outcome.ok and outcome.value is not None:
        return dataclasses.replace(outcome.value, attempts=outcome.attempts, worker=outcome.worker)
    lost = outcome.error_type in ("WorkerCrashedError", "NodeDiedError", "ActorDiedError", "OutOfMemoryError")
    status = "lost" if lost else "interrupted" if outcome.error_type == "TaskCancelledError" else "failed"
    return RunRecord(
        name=name,
        status=status,
        folder=f"{RUNS}/{name}",
        error=outcome.error,
        seconds=outcome.seconds,
        attempts=outcome.attempts,
        worker=outcome.worker,
    )


def _check_folder(root: Path) -> None:
    if root.exists() and not root.is_dir():
        raise InputFileError(root, "exists and is not a folder (--out)")
    if root.is_dir() and any(root.iterdir()) and not (root / MARKER).is_file():
        raise InputFileError(
            root, f"is not empty and not a batch folder (no {MARKER}); choose a new --out folder"
        )
    from tadreamer.io.atomic import check_output_location

    check_output_location(root / MARKER, "--out")


def _write_marker(root: Path, spec: BatchSpec, executor: Executor, stamp: str) -> None:
    from tadreamer.io.atomic import read_json, write_json_atomic

    marker = root / MARKER
    previous = read_json(marker) if marker.is_file() else {}
    text = spec.path.read_bytes()
    invocations = list(previous.get("invocations", [])) if isinstance(previous, dict) else []
    invocations.append(
        {
            "started_utc": stamp,
            "spec": str(spec.path),
            "spec_sha256": hashlib.sha256(text).hexdigest(),
            "executor": executor.describe(),
            "runs": [r.name for r in spec.runs],
        }
    )
    write_json_atomic(marker, {"kind": "tadreamer-batch", "runs_folder": RUNS, "invocations": invocations})


def _machine() -> str:
    from tadreamer.experiments.bench_context import machine

    return machine()
