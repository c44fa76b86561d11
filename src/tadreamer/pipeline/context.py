"""One run's shared state and the helper every stage goes through (skip on resume, or run and record)."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from tadreamer.io.rundir import RunDirectory, StageOutputs
from tadreamer.pipeline.backends import Backends
from tadreamer.pipeline.config import RunConfig
from tadreamer.pipeline.events import EventSink, PipelineEvent

__all__ = ["RunContext"]

T = TypeVar("T")


@dataclass
class RunContext:
    """The run directory, the config, the backends (built on first use) and the event sink."""

    run: RunDirectory
    config: RunConfig
    backends: Backends
    on_event: EventSink | None = None
    decisions: list[dict[str, Any]] = field(default_factory=list)
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    @property
    def root(self) -> Path:
        return self.run.root

    def emit(self, kind: str, stage: str, message: str = "", **extra: Any) -> None:
        if self.on_event is not None:
            self.on_event(PipelineEvent(kind, stage, message, **extra))

    def store_manifest(self, key: str, value: Any) -> None:
        """Store a section of run.json (``key`` → ``value``, plain JSON values) and save it."""
        self.run.manifest[key] = value
        self.run.save()

    def decide(self, stage: str, decision: str, reason: str, **details: Any) -> None:
        """Record a decision (run.json ``decisions``, the report) and tell the UI."""
        entry = {"stage": stage, "decision": decision, "reason": reason, **details}
        self.decisions.append(entry)
        self.run.manifest["decisions"] = self.decisions
        self.run.save()
        self.emit("decision", stage, f"{decision}: {reason}")

    def stage(
        self,
        name: str,
        files: Mapping[str, Path],
        options: Mapping[str, Any],
        body: Callable[[StageOutputs], T],
        load: Callable[[], T],
        *,
        folder: Path | None = None,
        describe: Callable[[T], str] | None = None,
    ) -> T:
        """Skip ``name`` when its outputs are intact and its inputs (``files`` by role, ``options``)
        hash as recorded, returning ``load()``; else run ``body`` and record what it wrote.

        ``folder`` is the stage's folder that the body replaces: every file in it must be one this
        stage wrote, unchanged (else an error names the file and nothing is touched).
        """
        inputs = self.run.input_hashes(files, options)
        if self.run.can_skip(name, inputs):
            value = load()
            self.skipped.append(name)
            self.emit("skip", name, "inputs unchanged; outputs reused")
            return value
        if folder is not None:
            self.run.check_replaceable(name, folder)
        self.emit("start", name)
        started = time.perf_counter()
        try:
            with self.run.timed_stage(name, inputs) as outputs:
                value = body(outputs)
        except BaseException as exc:
            self.emit("failed", name, str(exc) or type(exc).__name__)
            raise
        self.ran.append(name)
        took = time.perf_counter() - started
        self.emit("done", name, (describe(value) if describe else "") + f" ({took:.1f} s)")
        return value
