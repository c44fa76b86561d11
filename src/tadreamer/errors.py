"""Domain errors. The CLI prints these as one line and exits non-zero; anything else is a bug."""

from __future__ import annotations

from pathlib import Path


class TadreamerError(Exception):
    """Base class for every error a user can cause and fix (bad file, bad flag, infeasible task)."""


class ValidationError(TadreamerError, ValueError):
    """An in-memory value breaks a documented contract (shape, finiteness, range)."""


class InputFileError(TadreamerError):
    """A file given by the user cannot be used; the message names the file and the problem."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ConfigError(TadreamerError):
    """A configuration value (flag, TOML key, environment variable) is missing or invalid."""


class MissingDependencyError(TadreamerError, ImportError):
    """An optional dependency is not installed; the message says which extra to install."""
