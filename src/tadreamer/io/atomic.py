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
from collections.abc import Iterable, Iterator, Mapping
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
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        _raise_for_target(exc, tmp, target)
        raise


class OutputPathError(InputFileError):
    """An output path that cannot be written as asked: a folder where a file goes, a path below a
    file, a folder without write permission, one of the inputs, or an existing file without force.

    ``flag`` (e.g. ``--out``) names the option the path came from, so the message says which one.
    """

    def __init__(self, path: str | Path, problem: str, flag: str | None = None) -> None:
        super().__init__(path, problem)
        self.flag = flag
        if flag:
            self.args = (f"{flag} {self.path}: {problem}",)


#: ``(what, path)`` pairs naming the inputs an output may not replace; None paths are skipped.
Inputs = Iterable[tuple[str, "str | Path | None"]]


def check_output_location(path: str | Path, flag: str | None = None) -> Path:
    """Refuse ``path`` when a folder above it is a file or the nearest existing one is not writable.

    Missing folders above ``path`` are fine (the writers create them); this runs before any work
    so that a filesystem problem is one line naming the path, not a traceback after the computation.
    """
    target = Path(path)
    ancestor = target.absolute().parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputPathError(target, f"cannot write there: {ancestor} is a file, not a folder", flag)
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputPathError(target, f"cannot write in {ancestor} (permission denied)", flag)
    return target


def check_output_file(
    path: str | Path, *, force: bool = False, inputs: Inputs = (), flag: str | None = None
) -> Path:
    """Check that file ``path`` may be written: not a folder, writable, not an input (nor a file
    inside an input folder), and, when it exists, only with ``force``."""
    target = Path(path)
    if target.is_dir():
        raise OutputPathError(target, "is a folder; give a file name", flag)
    check_output_location(target, flag)
    resolved = target.resolve()
    for what, given in inputs:
        if given is None:
            continue
        source = Path(given).resolve()
        if resolved == source:
            raise OutputPathError(target, f"output path is also an input ({what}); choose another one", flag)
        if source.is_dir() and source in resolved.parents and target.exists():
            raise OutputPathError(target, f"would replace a file inside the input {what} ({given})", flag)
    if (target.exists() or target.is_symlink()) and not force:
        raise OutputPathError(target, "exists; pass --force to replace it", flag)
    return target


def check_output_dir(
    out: str | Path, *, force: bool = False, inputs: Inputs = (), flag: str | None = None
) -> Path:
    """Check that folder ``out`` may be (re)written: never over an input, writable, and not over a
    non-empty folder unless ``force``."""
    target = Path(out)
    out_r = target.resolve()
    for what, path in inputs:
        if path is None:
            continue
        p = Path(path).resolve()
        if out_r == p or out_r in p.parents:
            problem = f"the output folder would contain or replace the input {what}"
            raise OutputPathError(target, problem, flag)
    if target.exists():
        if not target.is_dir():
            raise OutputPathError(target, "exists and is not a folder", flag)
        if not os.access(target, os.W_OK | os.X_OK):
            raise OutputPathError(target, "cannot write in it (permission denied)", flag)
        if any(target.iterdir()) and not force:
            raise OutputPathError(target, "exists and is not empty; pass --force to replace it", flag)
    check_output_location(target, flag)
    return target


def prepare_output_dir(out: str | Path, *, force: bool, inputs: Inputs = (), flag: str | None = None) -> Path:
    """Check that folder ``out`` may be (re)written (:func:`check_output_dir`) and return it.

    ``inputs`` are ``(what, path)`` pairs such as ``("bag", bag_path)``; ``out`` may neither be one of
    them nor contain one.
    """
    return check_output_dir(out, force=force, inputs=inputs, flag=flag)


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


@contextlib.contextmanager
def staged_path(path: str | Path) -> Iterator[Path]:
    """A path that does not exist yet, in a private temp folder beside ``path``, for writers that
    create their target themselves (a ROS bag file or rosbag2 folder). On success what was written
    there replaces ``path`` (file or folder; an old one is removed); on any failure, Ctrl-C included,
    the temp folder goes and ``path`` is left as it was."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    holder = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    staged = holder / target.name
    try:
        yield staged
        if not (staged.exists() or staged.is_symlink()):
            raise FileNotFoundError(2, "the writer produced nothing", str(staged))
        old = holder / ".replaced"
        if target.exists() or target.is_symlink():
            os.replace(target, old)
        try:
            os.replace(staged, target)
        except BaseException:
            if old.exists() or old.is_symlink():
                os.replace(old, target)  # put the previous one back
            raise
    except BaseException as exc:
        _raise_for_target(exc, holder, target)
        raise
    finally:
        shutil.rmtree(holder, ignore_errors=True)


def _raise_for_target(exc: BaseException, temp: Path, target: Path) -> None:
    """A filesystem error about the hidden temp path is re-raised naming the target the user asked
    for (same errno, so the same OSError subclass); anything else is left alone."""
    if not isinstance(exc, OSError) or exc.filename is None:
        return
    names = {str(exc.filename), str(exc.filename2)}
    if any(name == str(temp) or name.startswith(f"{temp}{os.sep}") for name in names):
        raise OSError(exc.errno, exc.strerror, str(target)) from exc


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


def write_files_atomic(contents: Mapping[str | Path, str | bytes]) -> list[Path]:
    """Write several files all or none: each goes to a temp file beside its target, and only when
    every one is written are they renamed into place (text is UTF-8)."""
    with contextlib.ExitStack() as stack:
        for path, data in contents.items():
            tmp = stack.enter_context(atomic_path(path))
            tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
    return [Path(p) for p in contents]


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
