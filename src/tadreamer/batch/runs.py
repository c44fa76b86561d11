"""One batch run as a task: DIR/runs/NAME through ``run_pipeline``, and the record of what it did.

:func:`execute_run` is what a worker runs (in this process or on Ray): it renders a scenario's
simulated observation (into a temporary folder, as ``tadreamer demo`` does), runs the pipeline into
the run folder with the pipeline's own resume rules (a folder with a ``run.json`` is resumed: its
unchanged stages are skipped), and returns a :class:`RunRecord` of plain data read from the run's
``run.json``. A run that fails is a record with its error, not an exception, so the batch goes on.
A scenario run is judged by the pipeline against the scenario's truth (run.json ``verdict``); once
it finished, ``batch-run.json`` in its folder holds the fingerprint of its spec, so resuming a batch whose
runs all finished unchanged renders no scene at all (it only reads the run folders).
"""

from __future__ import annotations

import contextlib
import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tadreamer.batch.quota import RunQuota
from tadreamer.batch.spec import RunSpec
from tadreamer.errors import TadreamerError
from tadreamer.io.atomic import write_json_atomic

__all__ = ["RUNS", "RunRecord", "execute_run"]

#: The batch folder's subfolder of run folders: DIR/runs/NAME.
RUNS = "runs"


@dataclass(frozen=True)
class RunRecord:
    """What one run did: ``status`` (the run's ``ok``/``failed``/``interrupted``, or ``lost``, or
    ``not run``), its ``error``, whether its stages were ``resumed`` from an earlier invocation and
    which were ``skipped`` now, the seconds of every stage as ``run.json`` records them, the
    ``spend`` (generations, video seconds, VLM tokens…), the ``result`` (candidate, length…), the
    ``checks`` against a simulated scenario's exact world, wall ``seconds`` and ``attempts``."""

    name: str
    status: str
    folder: str
    error: str | None = None
    simulated: bool = False
    resumed: bool = False
    skipped: tuple[str, ...] = ()
    stage_s: dict[str, float] = field(default_factory=dict)
    spend: dict[str, Any] = field(default_factory=dict)
    result: dict[str, Any] = field(default_factory=dict)
    checks: dict[str, bool] = field(default_factory=dict)
    seconds: float = 0.0
    attempts: int = 1
    worker: str = ""

    @property
    def success(self) -> bool:
        """Finished, and (for a simulated scenario) judged right on every check."""
        return self.status == "ok" and all(self.checks.values())

    def to_dict(self) -> dict[str, Any]:
        data = dict(self.__dict__)
        data["skipped"] = list(self.skipped)
        data["success"] = self.success
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunRecord:
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        known["skipped"] = tuple(known.get("skipped", ()))
        return cls(**known)


def execute_run(run: RunSpec, root: str, quota: Any, budget_videos: int | None) -> RunRecord:
    """Run (or resume) ``run`` into ``root``/runs/NAME; ``quota`` is the batch's shared
    :class:`~tadreamer.batch.quota.VideoQuota` (or its actor's proxy)."""
    from tadreamer.pipeline import run_pipeline

    out = Path(root) / RUNS / run.name
    share = RunQuota(quota, run.name, budget_videos)
    started = time.perf_counter()
    resumed = (out / "run.json").is_file()
    error, skipped = None, ()
    if resumed and _finished_unchanged(run, out):  # nothing to do: no scene to render, no stage to check
        every = tuple(json.loads((out / "run.json").read_text(encoding="utf-8")).get("stages") or {})
        return _record(run, out, None, True, every, time.perf_counter() - started)
    quota.begin(run.name)  # slots an earlier attempt held (a lost worker) are free again
    try:
        with tempfile.TemporaryDirectory(prefix="tadreamer-batch-") as tmp:
            observation = None
            if run.kind == "scenario":
                observation = Path(tmp) / "observation"
                render_scenario(run, observation)
            config = run.run_config(out, observation)
            judge = None
            if run.kind == "scenario":
                from tadreamer.experiments.verdict import judge_sim_run

                judge = judge_sim_run
            try:
                result = run_pipeline(
                    config, resume=resumed, backends={"budget": share, "video_slots": share}, judge=judge
                )
                skipped = tuple(name for name, state, _, _ in result.stages if state == "skipped")
                if run.kind == "scenario":
                    write_json_atomic(out / BATCH_RECORD, {"fingerprint": _fingerprint(run)})
            except TadreamerError as exc:
                error = str(exc)
    finally:
        quota.end(run.name)
    return _record(run, out, error, resumed, skipped, time.perf_counter() - started)


def render_scenario(run: RunSpec, folder: Path) -> None:
    """A scenario run's simulated observation (the demo's camera unless ``run.sim`` says otherwise;
    its sensor noise from the run's seed)."""
    from tadreamer.experiments.demo import DEMO_CAMERA
    from tadreamer.sim.camera import CameraConfig
    from tadreamer.sim.observation import ObservationConfig, write_observation
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.tof import ToFConfig

    sim = run.sim
    camera = CameraConfig(
        int(sim.get("width", DEMO_CAMERA["width"])),
        int(sim.get("height", DEMO_CAMERA["height"])),
        float(sim.get("hfov_deg", DEMO_CAMERA["hfov_deg"])),
    )
    tof = ToFConfig()
    tof = ToFConfig(width=int(sim.get("tof_width", tof.width)), height=int(sim.get("tof_height", tof.height)))
    config = ObservationConfig(
        camera=camera, tof=tof, frames=int(sim.get("frames", ObservationConfig.frames))
    )
    write_observation(get_scenario(run.source), folder, seed=run.seed or 0, config=config)


#: The checks of a simulated run (run.json "verdict"; bench pipeline's terms).
_CHECKS = ("reached", "collision_free", "modes")
#: Beside a finished scenario run: the fingerprint of what it was run from (a resume compares it).
BATCH_RECORD = "batch-run.json"


def _fingerprint(run: RunSpec) -> str:
    """The run's effective config (its folder and rendered observation named by placeholders: a
    moved batch folder is the same batch) and the package's version: a scenario run with the same
    fingerprint renders the same observation and runs the same stages."""
    import hashlib

    import tadreamer

    config = run.run_config(Path("<run>"), Path("<run>") / "observation").to_dict()
    text = json.dumps({"version": tadreamer.__version__, "config": config}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _finished_unchanged(run: RunSpec, out: Path) -> bool:
    """A scenario run that finished ``ok`` from the same spec and version, with every file its
    stages recorded still there: resuming it would render the scene only to skip every stage."""
    if run.kind != "scenario":
        return False
    try:
        manifest = json.loads((out / "run.json").read_text(encoding="utf-8"))
        recorded = json.loads((out / BATCH_RECORD).read_text(encoding="utf-8")).get("fingerprint")
    except (OSError, ValueError, AttributeError):
        return False
    if manifest.get("status") != "ok" or recorded != _fingerprint(run):
        return False
    outputs = [rel for entry in (manifest.get("stages") or {}).values() for rel in entry.get("outputs") or {}]
    return all((out / rel).is_file() for rel in outputs)


def _record(
    run: RunSpec,
    out: Path,
    error: str | None,
    resumed: bool,
    skipped: tuple[str, ...],
    seconds: float,
) -> RunRecord:
    manifest: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):  # no run.json: the run failed before it began
        manifest = json.loads((out / "run.json").read_text(encoding="utf-8"))
    status = str(manifest.get("status") or ("failed" if error else "ok"))
    if error is not None and status in ("ok", "running"):
        status = "failed"
    checks: dict[str, bool] = {}
    verdict = manifest.get("verdict") or {}
    if run.kind == "scenario" and status == "ok" and error is None:
        if all(isinstance(verdict.get(k), bool) for k in _CHECKS):
            checks = {k: bool(verdict[k]) for k in _CHECKS}  # the pipeline's judge, in run.json
        else:
            from tadreamer.experiments.pipeline_bench import BenchOptions, judge_run

            checks, _ = judge_run(run.source, out, BenchOptions())
    stages = manifest.get("stages") or {}  # every stage's seconds, the report's included
    stage_s = {
        k: float(v["seconds"])
        for k, v in stages.items()
        if isinstance(v, dict) and isinstance(v.get("seconds"), int | float)
    }
    return RunRecord(
        name=run.name,
        status=status,
        folder=f"{RUNS}/{run.name}",
        error=error,
        simulated=bool(manifest.get("simulated", run.kind == "scenario")),
        resumed=resumed,
        skipped=skipped,
        stage_s=stage_s,
        spend=dict(manifest.get("spend") or {}),
        result=dict(manifest.get("result") or {}),
        checks=checks,
        seconds=seconds,
    )
