"""The one typed-schema helper under every config loader (run config, calibration options, planner
config, imagine config, batch spec, backend options).

A setting is a frozen-dataclass field; its type hint says what a TOML value may be, its metadata
(:func:`setting`) the range, the choices, the help text and, for the run config, the CLI flag.
:func:`parse_record` turns a TOML table into the record, checking unknown keys, types and ranges;
every problem is a :class:`SettingError` naming the dotted key (``plan.robot.radius``), to which
the caller adds the file (:meth:`SettingError.at`), so the user sees one line::

    run.toml: calibrate.options.icp.max_iterations: must be an integer >= 1, but got 0

:func:`keys` lists a record's settings as dotted names with their types (batch overrides, flags).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

from tadreamer.errors import ConfigError, ValidationError

__all__ = [
    "SettingError",
    "check_range",
    "check_record",
    "keys",
    "parse_record",
    "parse_value",
    "setting",
    "unknown_key",
]

T = TypeVar("T")


class SettingError(ConfigError, ValidationError):
    """One bad setting: its dotted ``key``, the ``problem``, and the ``file`` once known.

    A :class:`ConfigError` (the CLI prints it as one line) and a :class:`ValidationError` (the
    in-memory records raise it for a value out of range) alike."""

    def __init__(self, key: str, problem: str, file: str | Path | None = None) -> None:
        self.key, self.problem, self.file = key, problem, None if file is None else Path(file)
        where = f"{key}: " if key else ""
        super().__init__(f"{self.file}: {where}{problem}" if self.file is not None else f"{where}{problem}")

    def under(self, prefix: str) -> SettingError:
        """The same error with its key inside ``prefix`` (``"calibrate.options"``)."""
        key = f"{prefix}.{self.key}" if self.key else prefix
        return SettingError(key, self.problem, self.file)

    def at(self, file: str | Path | None) -> SettingError:
        """The same error naming ``file`` (unchanged when it already names one, or ``file`` is None)."""
        return self if file is None or self.file is not None else SettingError(self.key, self.problem, file)


def setting(
    default: Any = dataclasses.MISSING,
    help: str = "",
    *,
    minimum: float | None = None,
    strict: bool = False,
    maximum: float | None = None,
    choices: tuple[Any, ...] | None = None,
    flag: str | None = None,
    metavar: str | None = None,
    factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with its schema: ``minimum`` (``>`` when ``strict``, else ``>=``),
    ``maximum`` (``<=``), ``choices``, ``help``; ``flag``/``metavar`` make it a CLI option."""
    meta = {"help": help, "minimum": minimum, "strict": strict, "maximum": maximum, "choices": choices,
            "flag": flag, "metavar": metavar}  # fmt: skip
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def unknown_key(key: str, known: typing.Iterable[str]) -> SettingError:
    """The error for a key the schema does not have (a hint when it looks like a secret)."""
    name = key.rpartition(".")[2]
    hint = " (keys come only from the environment)" if "key" in name.lower() and name != "key_env" else ""
    return SettingError(key, f"unknown key{hint}; known keys: {', '.join(known)}")


def check_range(key: str, value: Any, meta: Mapping[str, Any]) -> None:
    """``value`` within the field's ``choices`` / ``minimum`` / ``maximum`` (None passes)."""
    if value is None:
        return
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise SettingError(key, f"must be one of {', '.join(map(repr, choices))}, but got {value!r}")
    low, high = meta.get("minimum"), meta.get("maximum")
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    if (low is not None or high is not None) and not math.isfinite(value):
        raise SettingError(key, f"must be finite, but got {value!r}")
    if low is not None and (value <= low if meta.get("strict") else value < low):
        raise SettingError(key, f"must be {'>' if meta.get('strict') else '>='} {low:g}, but got {value!r}")
    if high is not None and value > high:
        raise SettingError(key, f"must be <= {high:g}, but got {value!r}")


_WORDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string", Path: "a path",
          dict: "a table", tuple: "an array", list: "an array"}  # fmt: skip


def parse_value(key: str, value: Any, hint: Any, base: Path | None = None) -> Any:
    """A TOML ``value`` as the type ``hint`` says (ints pass for floats; strings for paths,
    relative to ``base``; a table for a Mapping); SettingError otherwise."""
    arms = _arms(hint)
    for arm in arms:
        origin = typing.get_origin(arm) or arm
        if arm is type(None):
            continue
        if origin is typing.Literal:
            if value in typing.get_args(arm):
                return value
            continue
        if origin is bool and isinstance(value, bool):
            return value
        if isinstance(value, bool):
            continue
        if origin is int and isinstance(value, int):
            return value
        if origin is float and isinstance(value, int | float):
            return float(value)
        if origin is str and isinstance(value, str):
            return value
        if origin is Path and isinstance(value, str | Path):
            p = Path(value).expanduser()
            return p if p.is_absolute() or base is None else base / p
        if origin in (Mapping, dict, typing.Mapping) and isinstance(value, dict):
            return dict(value)
        if origin in (tuple, list) and isinstance(value, list | tuple):
            return tuple(value)
    literals = [v for a in arms if typing.get_origin(a) is typing.Literal for v in typing.get_args(a)]
    if literals:
        raise SettingError(key, f"must be one of {', '.join(map(repr, literals))}, but got {value!r}")
    names = " or ".join(
        dict.fromkeys(_WORDS.get(typing.get_origin(a) or a, str(a)) for a in arms if a is not type(None))
    )
    raise SettingError(key, f"must be {names}, but got {value!r}")


def parse_record(cls: type[T], table: Any, prefix: str = "", base: Path | None = None) -> T:
    """The frozen dataclass ``cls`` from a TOML ``table``: keys left out keep their defaults; nested
    dataclass fields are parsed from nested tables. Errors are SettingErrors naming the dotted key
    under ``prefix``; a ValidationError raised by ``cls`` itself keeps its message."""
    if not isinstance(table, Mapping):
        raise SettingError(prefix, f"must be a table, but got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    values: dict[str, Any] = {}
    for name, value in table.items():
        key = f"{prefix}.{name}" if prefix else name
        if name not in fields:
            raise unknown_key(key, fields)
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            values[name] = parse_record(hint, value, key, base)  # type: ignore[arg-type]
            continue
        values[name] = parse_value(key, value, hint, base)
        check_range(key, values[name], fields[name].metadata)
    try:
        return cls(**values)
    except SettingError as exc:
        raise exc if not prefix or exc.key.startswith(f"{prefix}.") else exc.under(prefix) from None


def keys(cls: type[Any], prefix: str = "") -> Iterator[tuple[str, Any, dataclasses.Field[Any]]]:
    """(dotted key, type hint, field) of every setting of ``cls``, nested records flattened."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(hints[f.name]):
            yield from keys(hints[f.name], key)
        else:
            yield key, hints[f.name], f


def _arms(hint: Any) -> tuple[Any, ...]:
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return typing.get_args(hint)
    return (hint,)


def check_record(record: Any, prefix: str = "") -> None:
    """Every setting of the built ``record`` within its range and choices (values that arrived
    after parsing, such as flags and batch overrides, are checked here)."""
    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        key = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_record(value, key)
        else:
            check_range(key, value, f.metadata)
