"""Atomic file writes: write a sibling temp file, then rename over the target.

A reader never sees a half-written artifact, and a failed write leaves the old file (if any)
untouched. Used for every output the project writes.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from tadreamer.errors import InputFileError


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temp path next to ``path``; on success it replaces ``path``, on error it is removed.

    The temp name keeps the target's suffix so writers that dispatch on it (PLY, PNG, MP4) work.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{target.stem}.", suffix=f".tmp{target.suffix}", dir=target.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual permissions
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def prepare_output_dir(
    out: str | Path, *, force: bool, inputs: Iterable[tuple[str, str | Path]] = ()
) -> Path:
    """Check that folder ``out`` may be (re)written: never over an input, and not over files unless ``force``.

    ``inputs`` are ``(what, path)`` pairs such as ``("bag", bag_path)``; ``out`` may neither be one of
    them nor contain one.
    """
    target = Path(out)
    out_r = target.resolve()
    for what, path in inputs:
        p = Path(path).resolve()
        if out_r == p or out_r in p.parents:
            raise InputFileError(target, f"the output folder would contain or replace the input {what}")
    if target.exists():
        if not target.is_dir():
            raise InputFileError(target, "exists and is not a folder")
        if any(target.iterdir()) and not force:
            raise InputFileError(target, "exists and is not empty; pass --force to replace it")
    return target


@contextlib.contextmanager
def staged_directory(out: str | Path) -> Iterator[Path]:
    """A temp folder beside ``out``; on success it replaces ``out``, on failure it is removed.

    Readers never see a half-written output folder, and a failed run leaves the previous one intact.
    Check the target first with :func:`prepare_output_dir`.
    """
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it private; the result should be an ordinary folder
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old: Path | None = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        os.replace(target, old / target.name)
    try:
        os.replace(tmp, target)
    except BaseException:
        if old is not None:  # put the previous folder back
            os.replace(old / target.name, target)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, data: Any, indent: int | None = 2) -> Path:
    """JSON with a trailing newline; NaN/inf are refused (JSON has no such numbers)."""
    return write_text_atomic(path, json.dumps(data, indent=indent, allow_nan=False) + "\n")


def read_json(path: str | Path) -> Any:
    """Parse a JSON file; errors name the file and the line."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(p, "file not found") from None
    except IsADirectoryError:
        raise InputFileError(p, "is a directory, expected a JSON file") from None
    except UnicodeDecodeError:
        raise InputFileError(p, "not a UTF-8 text file") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(p, f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None


def ensure_not_input(outputs: Iterable[str | Path | None], inputs: Iterable[str | Path | None]) -> None:
    """Refuse to write an output over a file the user gave as input (nothing a user gave is lost)."""
    resolved_inputs = {Path(p).resolve() for p in inputs if p is not None}
    for out in outputs:
        if out is not None and Path(out).resolve() in resolved_inputs:
            raise InputFileError(out, "output path is also an input; choose another output path")
