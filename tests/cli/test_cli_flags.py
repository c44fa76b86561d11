"""One meaning per flag name across every command, one placeholder style in every --help, the
renamed flags saying what they became, and one default mode policy for `plan` and the pipeline."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from tadreamer.cli import app
from tadreamer.cli.app import COMMANDS, RENAMED_FLAGS, load_command

runner = CliRunner()
CLI_SOURCES = sorted((Path(__file__).resolve().parents[2] / "src" / "tadreamer" / "cli").glob("*.py"))


def _leaves() -> list[tuple[str, Any]]:
    out = []
    for name in COMMANDS:
        command = load_command(name)
        if hasattr(command, "commands"):  # a group (typer vendors its own click classes)
            out += [(f"{name} {sub}", cmd) for sub, cmd in command.commands.items()]
        else:
            out.append((name, command))
    return out


LEAVES = _leaves()


def _kind(param: Any) -> str:
    """What a flag takes: nothing (an on/off flag), a path, one of fixed choices, or a typed value."""
    if param.is_flag:
        return "flag"
    descriptor = param.type_descriptor
    if descriptor.is_path:
        return "path"
    return "choice" if descriptor.is_choice else str(param.bare_type())


def test_a_flag_name_takes_the_same_kind_of_value_in_every_command():
    kinds: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for path, command in LEAVES:
        for param in command.params:
            if param.param_type_name == "option":
                for flag in (*param.opts, *param.secondary_opts):
                    kinds[flag][_kind(param)].append(path)
    clashes = {flag: dict(by) for flag, by in kinds.items() if len(by) > 1}
    assert not clashes, clashes


def _preflight_directions() -> dict[str, dict[str, list[str]]]:
    """Each flag name a command hands to ``preflight`` (the output policy every command applies
    before it reads anything): ``files``/``folders`` are what it writes, ``inputs`` what it reads;
    by direction, the CLI modules that say so."""
    found: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for source in CLI_SOURCES:
        for node in ast.walk(ast.parse(source.read_text(encoding="utf-8"))):
            if not (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "preflight"):
                continue
            for keyword in node.keywords:
                direction = {"files": "output", "folders": "output", "inputs": "input"}.get(keyword.arg or "")
                for sub in ast.walk(keyword.value) if direction else ():
                    if isinstance(sub, ast.Dict):
                        for key in sub.keys:
                            if isinstance(key, ast.Constant) and str(key.value).startswith("--"):
                                found[key.value][direction].append(source.stem)
    return found


def test_a_flag_name_is_an_input_in_every_command_or_an_output_in_every_command():
    directions = _preflight_directions()
    assert "output" in directions["--out"] and "input" in directions["--config"]  # the scan sees them
    clashes = {flag: dict(by) for flag, by in directions.items() if len(by) > 1}
    assert not clashes, clashes


def test_every_placeholder_in_every_help_is_an_upper_case_word_or_the_choices():
    for path, command in LEAVES:
        ctx = typer.Context(command, info_name=path)
        for param in command.params:
            shown = param.display_type_rich(ctx)
            if shown is None:
                continue
            assert "<" not in shown and ">" not in shown, (path, param.name, shown)
            assert shown.upper() == shown or "|" in shown, (path, param.name, shown)
    text = runner.invoke(app, ["calibrate", "--help"], terminal_width=200).output
    assert "<path>" not in text and "<float>" not in text and " PATH " in text and " FLOAT " in text


@pytest.mark.parametrize(("command", "old"), sorted(RENAMED_FLAGS))
def test_a_renamed_flag_says_what_it_became_in_one_line(command, old):
    new, why = RENAMED_FLAGS[(command, old)]
    (leaf,) = [c for path, c in LEAVES if path == command]
    flags = {f for p in leaf.params for f in (*p.opts, *p.secondary_opts)}
    assert new in flags
    result = runner.invoke(app, [*command.split(), old])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and f"{old} was renamed {new} ({why})" in lines[0]


def test_plan_and_the_pipeline_default_to_the_same_mode_policy():
    from tadreamer.pipeline.config import PlanSettings

    plan = dict(LEAVES)["plan"]
    (policy,) = [p for p in plan.params if "--mode-policy" in p.opts]
    assert policy.default == PlanSettings().modes == "repair"
    assert "--modes" not in {f for p in plan.params for f in p.opts}  # reconstruct's file, only
