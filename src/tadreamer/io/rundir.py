"""Run directory: one folder per run, a ``run.json`` manifest, atomic writes for every artifact.

The manifest records the configuration, package versions, backends and, per stage, its status,
timing, the content hashes of its inputs and of the outputs it wrote. That is what makes a run
resumable (``../shared/DESIGN.md`` "Run directory"): a stage is skipped when its outputs are
still the ones it wrote and its inputs' hashes match; when an input changed it runs again, and
since a stage's outputs are the next stage's inputs, the stages after it follow. An output that
changed since the run wrote it is reported by path, never silently written over.

The manifest never stores secrets: configs pass through :func:`redact` before they are written
or hashed.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import json
import platform
import re
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from types import MappingProxyType
from typing import Any

from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.io.atomic import read_json, write_json_atomic

__all__ = [
    "STAGE_DIRS",
    "RunDirectory",
    "StageOutputs",
    "StageRecord",
    "hash_config",
    "hash_path",
    "package_versions",
    "redact",
]

MANIFEST = "run.json"
#: The stages that own a folder of the run, in pipeline order (the report is ``report.html`` at the root).
STAGE_DIRS = ("observation", "imagine", "reconstruct", "calibrate", "plan")
_CHUNK = 1 << 20
_SECRET_WORDS = frozenset(
    {
        "key",
        "apikey",
        "accesskey",
        "secretkey",
        "token",
        "secret",
        "password",
        "passwd",
        "authorization",
        "credential",
    }
)
_VERSIONED = ("tadreamer", "numpy", "scipy", "rosbags", "plyfile", "pypcd4", "av", "pydantic", "torch")


def package_versions() -> dict[str, str]:
    """Versions of Python, the platform and the installed packages that shape results."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in _VERSIONED:
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            out[name] = importlib.metadata.version(name)
    return out


def redact(config: Any) -> Any:
    """Copy of a JSON-like config with values under secret-looking keys replaced by '<redacted>'."""
    if isinstance(config, Mapping):
        return {k: "<redacted>" if _is_secret_key(k) and v else redact(v) for k, v in config.items()}
    if isinstance(config, list | tuple):
        return [redact(v) for v in config]
    return config


def _is_secret_key(key: object) -> bool:
    """'api_key', 'DASHSCOPE_API_KEY', 'auth-token' are secret; 'keyframes' or 'monkey' are not."""
    words = [w for w in re.split(r"[^a-z0-9]+", str(key).lower()) if w]
    return any(w in _SECRET_WORDS for w in words)


# --------------------------------------------------------------------------- content hashes


def hash_path(path: str | Path) -> str:
    """``"sha256:<hex>"`` of a file's bytes, or of a folder's files (names and contents).

    A folder hashes its files' relative POSIX paths and contents in sorted order, so the digest
    does not depend on the file system's listing order or on timestamps. Hidden entries (names
    starting with '.', such as the temp files of atomic writes) are left out.
    """
    p = Path(path)
    try:
        if p.is_dir():
            digest = hashlib.sha256()
            for rel, file in _visible_files(p):
                digest.update(rel.encode("utf-8") + b"\0" + _file_digest(file).encode("ascii") + b"\n")
            return f"sha256:{digest.hexdigest()}"
        return f"sha256:{_file_digest(p)}"
    except FileNotFoundError as exc:
        raise InputFileError(exc.filename or p, "not found") from None
    except OSError as exc:
        raise InputFileError(exc.filename or p, f"cannot be read ({exc.strerror or exc})") from None


def visible_files(folder: Path) -> list[Path]:
    """The files under ``folder`` that are not hidden (no part of their path starts with "."), sorted."""
    return [file for _, file in _visible_files(folder)]


def _visible_files(folder: Path) -> list[tuple[str, Path]]:
    files = []
    for file in folder.rglob("*"):
        rel = file.relative_to(folder)
        if any(part.startswith(".") for part in rel.parts) or file.is_dir():
            continue
        files.append((rel.as_posix(), file))
    return sorted(files)


def _file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def hash_config(config: Mapping[str, Any]) -> str:
    """``"sha256:<hex>"`` of a JSON-like config, independent of key order; secrets are redacted first,
    so a changed API key neither re-runs a stage nor leaves a trace of the key in the manifest."""
    try:
        text = json.dumps(redact(dict(config)), sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"stage options must be finite JSON values: {exc}") from None
    return f"sha256:{hashlib.sha256(text.encode('utf-8')).hexdigest()}"


# --------------------------------------------------------------------------- stage records


@dataclass(frozen=True)
class StageRecord:
    """A stage's entry in ``run.json``, as read back.

    ``inputs`` maps an input's role (``"measured"``, ``"options"``) to its content hash;
    ``outputs`` maps each written artifact's run-relative POSIX path to its content hash.
    ``status`` is ``"running"`` (started, not finished: a crash or a killed process), ``"ok"``,
    ``"failed"`` (the stage raised) or ``"interrupted"`` (Ctrl-C).
    """

    name: str
    status: str
    inputs: Mapping[str, str] = field(default_factory=dict)
    outputs: Mapping[str, str] = field(default_factory=dict)
    seconds: float | None = None
    info: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_manifest(cls, name: str, entry: Mapping[str, Any]) -> StageRecord:
        """The record of manifest entry ``entry``; ValueError when its inputs or outputs are not tables
        of strings."""
        known = {"status", "inputs", "outputs", "seconds"}
        for key in ("inputs", "outputs"):
            table = entry.get(key) or {}
            if not isinstance(table, dict) or not all(isinstance(v, str) for v in table.values()):
                raise ValueError(f"stage {name!r}: {key!r} must map names to hash strings")
        return cls(
            name=name,
            status=str(entry.get("status", "")),
            inputs=MappingProxyType(dict(entry.get("inputs") or {})),
            outputs=MappingProxyType(dict(entry.get("outputs") or {})),
            seconds=entry.get("seconds"),
            info=MappingProxyType({k: v for k, v in entry.items() if k not in known}),
        )


@dataclass
class StageOutputs:
    """Handed to the body of :meth:`RunDirectory.timed_stage`: register each artifact once written."""

    run: RunDirectory
    stage: str

    def add(self, path: str | Path) -> Path:
        """Record ``path`` (a file or folder inside the run, already written) with its content hash."""
        rel = self.run.relative(path)
        entry = self.run.manifest["stages"][self.stage]
        entry.setdefault("outputs", {})[rel] = hash_path(self.run.root / rel)
        self.run.save()
        return self.run.root / rel

    def add_files(self, folder: str | Path) -> list[str]:
        """Record every visible file under ``folder`` (inside the run), each with its own hash, so a
        file changed later is named by its own path. Returns their run-relative paths."""
        root = self.run.root / self.run.relative(folder)
        entry = self.run.manifest["stages"][self.stage].setdefault("outputs", {})
        added = []
        for rel, file in _visible_files(root):
            key = self.run.relative(root / rel)
            entry[key] = f"sha256:{_file_digest(file)}"
            added.append(key)
        self.run.save()
        return added

    def reset(self) -> None:
        """Forget the outputs an earlier run of the stage recorded (it is writing new ones)."""
        self.run.manifest["stages"][self.stage]["outputs"] = {}
        self.run.save()


@dataclass
class RunDirectory:
    """A run's folder and its manifest (``run.json``), written atomically after each change."""

    root: Path
    manifest: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def create(cls, root: str | Path, config: Mapping[str, Any] | None = None) -> RunDirectory:
        """Open ``root`` for a run, creating it; an existing manifest is kept (resume)."""
        path = Path(root)
        if path.exists() and not path.is_dir():
            raise InputFileError(path, "exists and is not a directory")
        path.mkdir(parents=True, exist_ok=True)
        run = cls.open(path) if (path / MANIFEST).exists() else cls(path)
        now = datetime.now(timezone.utc).isoformat(timespec="seconds")
        run.manifest.setdefault("created", now)
        run.manifest["updated"] = now
        run.manifest["versions"] = package_versions()
        if config is not None:
            run.manifest["config"] = redact(dict(config))
        run.manifest.setdefault("stages", {})
        run.manifest.setdefault("status", "running")
        run.save()
        return run

    @classmethod
    def open(cls, root: str | Path) -> RunDirectory:
        path = Path(root)
        data = read_json(path / MANIFEST)
        if not isinstance(data, dict):
            raise InputFileError(path / MANIFEST, "manifest must be a JSON object")
        stages = data.get("stages", {})
        if not isinstance(stages, dict) or not all(isinstance(v, dict) for v in stages.values()):
            raise InputFileError(path / MANIFEST, "'stages' must map stage names to JSON objects")
        return cls(path, data)

    def path(self, *parts: str) -> Path:
        """Path of an artifact inside the run (its parent folder is created)."""
        p = self.root / self.relative(self.root.joinpath(*parts))
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def stage_dir(self, stage: str) -> Path:
        """The folder of a stage (one of :data:`STAGE_DIRS`), created."""
        if stage not in STAGE_DIRS:
            raise ValidationError(f"unknown stage folder {stage!r}; expected one of: {', '.join(STAGE_DIRS)}")
        folder = self.root / stage
        folder.mkdir(parents=True, exist_ok=True)
        return folder

    def relative(self, path: str | Path) -> str:
        """Run-relative POSIX form of ``path`` (relative paths are taken from the run's root)."""
        p = Path(path)
        full = p if p.is_absolute() else self.root / p
        try:
            return full.resolve().relative_to(self.root.resolve()).as_posix()
        except ValueError:
            raise ValidationError(f"{path} is outside the run directory {self.root}") from None

    # ----------------------------------------------------------------------- hashing and resume

    def input_hashes(
        self, files: Mapping[str, str | Path], options: Mapping[str, Any] | None = None
    ) -> dict[str, str]:
        """Content hashes of a stage's inputs by role, plus ``"options"`` when given.

        A missing or unreadable input raises :class:`InputFileError` naming it.
        """
        hashes = {role: hash_path(path) for role, path in files.items()}
        if options is not None:
            hashes["options"] = hash_config(options)
        return hashes

    def stage_record(self, stage: str) -> StageRecord | None:
        """The stage's manifest entry, or None when the stage never started in this run."""
        entry = self.manifest.get("stages", {}).get(stage)
        if entry is None:
            return None
        try:
            return StageRecord.from_manifest(stage, entry)
        except ValueError as exc:
            raise InputFileError(self.root / MANIFEST, str(exc)) from None

    def can_skip(self, stage: str, inputs: Mapping[str, str]) -> bool:
        """True when ``stage`` finished, its inputs' hashes equal ``inputs`` and its outputs are intact.

        Every recorded output that still exists is checked first, whatever the answer: one whose
        content changed since the run wrote it raises :class:`InputFileError` naming it, so a re-run
        never writes over a file the user edited. A missing output just means the stage runs again.
        """
        record = self.stage_record(stage)
        if record is None:
            return False
        intact = True
        for rel, digest in record.outputs.items():
            path = self.root / rel
            if not path.exists():
                intact = False
            elif hash_path(path) != digest:
                raise InputFileError(
                    path,
                    f"changed since this run's {stage!r} stage wrote it; move it out of the run "
                    "folder (or start a new run) to resume",
                )
        return intact and record.status == "ok" and dict(record.inputs) == dict(inputs)

    def check_replaceable(self, stage: str, folder: str | Path) -> None:
        """Raise :class:`InputFileError` naming the first visible file under ``folder`` that this
        run's ``stage`` did not write as it is now (a file the user added or edited), so that a
        re-run never replaces it. A folder that does not exist is fine."""
        root = self.root / self.relative(folder)
        if not root.exists():
            return
        record = self.stage_record(stage)
        recorded = dict(record.outputs) if record is not None else {}
        killed_at = _killed_stage_start(record)
        for rel, file in _visible_files(root):
            if killed_at is not None and file.stat().st_mtime >= killed_at:
                continue  # written by this stage's own run that was killed before recording it
            key = self.relative(root / rel)
            digest = recorded.get(key)
            if digest is None:
                raise InputFileError(
                    file,
                    f"was not written by this run's {stage!r} stage, which must replace {root.name}/; "
                    "move it out of the run folder to resume",
                )
            if f"sha256:{_file_digest(file)}" != digest:
                raise InputFileError(
                    file,
                    f"changed since this run's {stage!r} stage wrote it; move it out of the run "
                    "folder (or start a new run) to resume",
                )

    def pop_stage(self, stage: str) -> dict[str, Any] | None:
        """Remove the stage's entry from the manifest and return it (an attempt being archived)."""
        entry = self.manifest.get("stages", {}).pop(stage, None)
        self.save()
        return entry

    def record_stage(self, stage: str, **info: Any) -> None:
        """Merge ``info`` (timings, backend names, spend) into the stage's manifest entry."""
        self.manifest.setdefault("stages", {}).setdefault(stage, {}).update(info)
        self.save()

    @contextlib.contextmanager
    def timed_stage(
        self, stage: str, inputs: Mapping[str, str] | None = None, **info: Any
    ) -> Iterator[StageOutputs]:
        """Run a stage's body: records ``inputs``, the outputs the body adds, seconds and status.

        The entry says ``"running"`` while the body runs (so a killed stage is never taken as done)
        and ``"ok"``, ``"failed"`` or ``"interrupted"`` after, also when the body raises. Outputs recorded by
        an earlier run of the stage are kept unless the body writes them again.
        """
        entry = self.manifest.setdefault("stages", {}).setdefault(stage, {})
        entry.pop("seconds", None)
        # when it started (epoch s), while it runs: what a killed stage left unrecorded in its own
        # folder is newer than this, and a resume may replace it (check_replaceable)
        entry.update(info, status="running", inputs=dict(inputs or {}), started=time.time())
        entry.setdefault("outputs", {})
        self.save()
        start = time.perf_counter()
        try:
            yield StageOutputs(self, stage)
        except BaseException as exc:
            status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
            entry.pop("started", None)
            self.record_stage(stage, status=status, seconds=time.perf_counter() - start)
            raise
        entry.pop("started", None)
        self.record_stage(stage, status="ok", seconds=time.perf_counter() - start)

    def set_status(self, status: str) -> None:
        self.manifest["status"] = status
        self.save()

    def save(self) -> None:
        self.manifest["updated"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        write_json_atomic(self.root / MANIFEST, self.manifest)


def _killed_stage_start(record: StageRecord | None) -> float | None:
    """When ``record``'s stage started, if it is still marked running (the process was killed
    mid-stage), else None."""
    if record is None or record.status != "running":
        return None
    started = record.info.get("started")
    return float(started) if isinstance(started, int | float) else None
