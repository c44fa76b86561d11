"""The typed-schema helper every config loader shares: types, ranges, unknown keys, nesting, and
one error form naming the file and the dotted key."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from tadreamer.errors import ConfigError, ValidationError
from tadreamer.schema import SettingError, check_record, keys, parse_record, setting


@dataclass(frozen=True)
class Inner:
    steps: int = setting(3, "iterations", minimum=1)
    mode: Literal["a", "b"] = setting("a", "which")


@dataclass(frozen=True)
class Outer:
    radius: float = setting(0.3, "m", minimum=0.0, strict=True, maximum=2.0)
    name: str | None = setting(None, "a label", flag="--name")
    where: Path | None = setting(None, "a file")
    inner: Inner = field(default_factory=Inner)


def test_a_table_becomes_the_record():
    got = parse_record(Outer, {"radius": 1, "where": "x.toml", "inner": {"mode": "b"}}, base=Path("/cfg"))
    assert got == Outer(radius=1.0, where=Path("/cfg/x.toml"), inner=Inner(mode="b"))
    assert isinstance(got.radius, float)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"radius": -3}, "plan.robot.radius: must be > 0, but got -3.0"),
        ({"radius": 2.5}, "plan.robot.radius: must be <= 2, but got 2.5"),
        ({"radius": "big"}, "plan.robot.radius: must be a number, but got 'big'"),
        ({"radius": True}, "plan.robot.radius: must be a number"),
        ({"radius": float("nan")}, "plan.robot.radius: must be finite"),
        ({"inner": {"steps": 0}}, "plan.robot.inner.steps: must be >= 1, but got 0"),
        ({"inner": {"steps": 2.5}}, "plan.robot.inner.steps: must be an integer"),
        ({"inner": {"mode": "c"}}, "plan.robot.inner.mode: must be one of 'a', 'b', but got 'c'"),
        ({"inner": 3}, "plan.robot.inner: must be a table"),
        ({"radus": 1}, "plan.robot.radus: unknown key; known keys: radius, name, where, inner"),
        ({"api_key": "x"}, "keys come only from the environment"),
    ],
)
def test_every_problem_is_one_setting_error_naming_the_dotted_key(table, message):
    with pytest.raises(SettingError) as info:
        parse_record(Outer, table, "plan.robot")
    error = info.value.at("run.toml")
    assert str(error).startswith("run.toml: plan.robot.") and message in str(error), str(error)
    assert isinstance(error, ConfigError) and isinstance(error, ValidationError)


def test_under_and_at_compose_once():
    e = SettingError("icp.rounds", "must be >= 1").under("calibrate.options").at("a.toml").at("b.toml")
    assert str(e) == "a.toml: calibrate.options.icp.rounds: must be >= 1"
    assert (e.key, e.problem, e.file) == ("calibrate.options.icp.rounds", "must be >= 1", Path("a.toml"))


def test_values_set_after_parsing_are_checked_too():
    with pytest.raises(SettingError, match=r"feedback.radius: must be > 0"):
        check_record(Outer(radius=0.0), "feedback")


def test_keys_flatten_nested_records_with_their_fields():
    listed = {key: f.metadata.get("flag") for key, _, f in keys(Outer, "x")}
    assert listed == {"x.radius": None, "x.name": "--name", "x.where": None, "x.inner.steps": None,
                      "x.inner.mode": None}  # fmt: skip
