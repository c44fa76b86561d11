"""Run directory: one folder per run, a ``run.json`` manifest, atomic writes for every artifact.

The manifest records the configuration, package versions, backends and per-stage timings so a
run can be reproduced and resumed. It never stores secrets: configs pass through
:func:`redact` before they are written.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import platform
import re
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from tadreamer.errors import InputFileError
from tadreamer.io.atomic import read_json, write_json_atomic

__all__ = ["RunDirectory", "package_versions", "redact"]

MANIFEST = "run.json"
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
        return cls(path, data)

    def path(self, *parts: str) -> Path:
        """Path of an artifact inside the run (its parent folder is created)."""
        p = self.root.joinpath(*parts)
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def record_stage(self, stage: str, **info: Any) -> None:
        """Merge ``info`` (timings, backend names, input hashes) into the stage's manifest entry."""
        self.manifest.setdefault("stages", {}).setdefault(stage, {}).update(info)
        self.save()

    @contextlib.contextmanager
    def timed_stage(self, stage: str, **info: Any) -> Iterator[None]:
        """Time a stage; records seconds and status ("ok" or "failed") even when it raises."""
        start = time.perf_counter()
        try:
            yield
        except BaseException:
            self.record_stage(stage, status="failed", seconds=time.perf_counter() - start, **info)
            raise
        self.record_stage(stage, status="ok", seconds=time.perf_counter() - start, **info)

    def set_status(self, status: str) -> None:
        self.manifest["status"] = status
        self.save()

    def save(self) -> None:
        self.manifest["updated"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        write_json_atomic(self.root / MANIFEST, self.manifest)
