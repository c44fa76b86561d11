"""DIR/summary.json and DIR/summary.md: every run's outcome, spend and stage times, and the totals.

Written after every finished run (atomically, both files or neither), so a batch stopped at any
point leaves a summary of what finished; the runs not finished yet are listed as ``not run``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tadreamer.batch.runs import RunRecord

__all__ = ["STAGES", "SUMMARY_JSON", "SUMMARY_MD", "BatchSummary", "success_text", "write_summary"]

SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"
#: The stage columns of the table, in pipeline order (feedback/… stages add to the total only).
STAGES = ("observation", "imagine", "reconstruct", "calibrate", "plan", "report")
#: Spend figures added up over the runs (run.json "spend").
SPEND_KEYS = ("generations", "video_seconds", "video_requests", "vlm_calls", "vlm_requests",
              "input_tokens", "output_tokens", "cache_hits")  # fmt: skip


@dataclass(frozen=True)
class BatchSummary:
    """The batch as it stands: its spec, executor, when and where it ran, the records in spec
    order (``not run`` for those that have not finished), the quota's figures and the wall time."""

    spec: str
    executor: str
    started_utc: str
    machine: str
    load: tuple[float, float, float]
    records: tuple[RunRecord, ...]
    seconds: float
    quota: dict[str, Any] = field(default_factory=dict)
    finished: bool = False

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.records:
            out[r.status] = out.get(r.status, 0) + 1
        return out

    @property
    def failed(self) -> tuple[RunRecord, ...]:
        return tuple(r for r in self.records if r.status not in ("ok", "not run"))

    def spend(self) -> dict[str, float]:
        """Every run's spend added up (each run's whole spend, earlier invocations included)."""
        total: dict[str, float] = dict.fromkeys(SPEND_KEYS, 0)
        for r in self.records:
            for key, value in r.spend.items():
                if isinstance(value, int | float) and not isinstance(value, bool):
                    total[key] = total.get(key, 0) + value
        return total

    def to_dict(self) -> dict[str, Any]:
        simulated = any(r.simulated for r in self.records)
        data: dict[str, Any] = {
            "benchmark": "batch",
            "spec": self.spec,
            "executor": self.executor,
            "started_utc": self.started_utc,
            "machine": self.machine,
            "load_average": [None if math.isnan(v) else v for v in self.load],
            "seconds": self.seconds,
            "finished": self.finished,
            "runs": len(self.records),
            "counts": self.counts,
            "succeeded": sum(r.success for r in self.records),
            "spend": self.spend(),
            "quota": self.quota,
            "simulated": simulated,
            "records": [r.to_dict() for r in self.records],
        }
        if simulated:
            data["note"] = "runs marked simulated used the sim backends (tadreamer.sim): not a model's output"
        return data

    def to_markdown(self) -> str:
        """One row per run: status, success (and which checks failed), spend, the time of every
        stage (``skipped`` for a stage this invocation did not run), the run's wall time, error."""
        head = ["run", "status", "success", "videos", "video s", "VLM tokens", *[f"{s} (s)" for s in STAGES]]
        lines = ["| " + " | ".join([*head, "wall (s)", "error"]) + " |", "|" + "---|" * (len(head) + 2)]
        for r in self.records:
            tokens = int(r.spend.get("input_tokens", 0)) + int(r.spend.get("output_tokens", 0))
            cells = [
                r.name + (" (sim)" if r.simulated else ""),
                r.status + (f", {r.attempts} attempts" if r.attempts > 1 else ""),
                success_text(r),
                str(int(r.spend.get("generations", 0))),
                f"{float(r.spend.get('video_seconds', 0)):.0f}",
                str(tokens),
                *[_stage_cell(r, s) for s in STAGES],
                "" if r.status == "not run" else _seconds(r.seconds),
                _cell_text(r.error or ("—" if r.status == "ok" else "")),
            ]
            lines.append("| " + " | ".join(cells) + " |")
        spend = self.spend()
        counts = ", ".join(f"{n} {s}" for s, n in sorted(self.counts.items()))
        lines += [
            "",
            f"{len(self.records)} runs ({counts}); {sum(r.success for r in self.records)} succeeded; "
            f"{int(spend['generations'])} videos requested ({spend['video_seconds']:.0f} s generated, "
            f"{int(spend['cache_hits'])} cache hits), {int(spend['input_tokens'])} VLM tokens in, "
            f"{int(spend['output_tokens'])} out.",
            f"{self.executor}; {self.machine}; load average {self.load[0]:.1f} at the start; "
            f"{self.seconds:.1f} s wall for the batch; {self.started_utc}"
            + ("" if self.finished else "; not finished (stopped, or still running)")
            + ".",
        ]
        if self.quota.get("budget_videos") is not None:
            lines.append(
                f"Budget: {self.quota['budget_videos']} videos; {self.quota.get('spent_before', 0)} recorded "
                f"before this invocation, {self.quota.get('granted', 0)} granted in it, "
                f"{self.quota.get('left')} left."
            )
        lines.append(
            "wall (s): each run's whole time in its worker in this invocation (rendering a scenario's "
            "observation, checking and skipping unchanged stages, judging included), so it exceeds the sum "
            "of the stage columns; a stage column says skipped when this invocation did not run it."
        )
        if any(r.simulated for r in self.records):
            lines.append(
                "Runs marked (sim) are simulated (sim backends, tadreamer.sim): not a model's output."
            )
        return "\n".join(lines) + "\n"


def write_summary(out: Path, summary: BatchSummary) -> None:
    """summary.json and summary.md in ``out``, both or neither."""
    from tadreamer.io.atomic import write_files_atomic

    write_files_atomic(
        {
            out / SUMMARY_JSON: json.dumps(summary.to_dict(), indent=2, allow_nan=False) + "\n",
            out / SUMMARY_MD: summary.to_markdown(),
        }
    )


def success_text(r: RunRecord) -> str:
    """``yes``, ``no (failed: reached, modes)``, ``no`` (failed run), or empty (not run)."""
    if r.status == "not run":
        return ""
    if r.success:
        return "yes"
    failed = [k for k, v in r.checks.items() if not v]
    if failed:
        return f"no (failed: {', '.join(failed)})"
    return "no (not planned)" if r.status != "ok" else "no"


def _stage_cell(r: RunRecord, stage: str) -> str:
    if stage in r.skipped:
        return "skipped"
    if r.status == "not run":
        return ""
    seconds = r.stage_s.get(stage)
    return "—" if seconds is None else _seconds(seconds)  # —: the run stopped before this stage


def _seconds(value: float | None) -> str:
    return "" if value is None else f"{value:.1f}"


def _cell_text(text: str, limit: int = 160) -> str:
    one = " ".join(text.split()).replace("|", "\\|")
    return one if len(one) <= limit else one[: limit - 1] + "…"


def pending(names: Sequence[str]) -> tuple[RunRecord, ...]:
    """Records of runs not finished yet."""
    from tadreamer.batch.runs import RUNS

    return tuple(RunRecord(name=n, status="not run", folder=f"{RUNS}/{n}") for n in names)
