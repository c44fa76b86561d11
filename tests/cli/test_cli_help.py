"""Help that tells the truth and teaches: nothing cut at 80 columns, the schemas and sources a user
needs (plan, calibrate), examples/robot.toml = --print-default-robot, and every `tadreamer` command
line in the README and the docs names commands and options that exist."""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from tadreamer.cli import app
from tadreamer.cli.app import COMMANDS, load_command

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
BOX = str.maketrans(dict.fromkeys("│╭╮╰╯─┃━", " "))


def _leaf_commands() -> list[tuple[list[str], Any]]:
    leaves = []
    for name in COMMANDS:
        command = load_command(name)
        if hasattr(command, "commands"):  # a group (typer vendors its own click classes)
            leaves += [([name, sub], cmd) for sub, cmd in command.commands.items()]
        else:
            leaves.append(([name], command))
    return leaves


LEAVES = _leaf_commands()


@pytest.mark.parametrize(("path", "command"), LEAVES, ids=[" ".join(p) for p, _ in LEAVES])
def test_help_is_not_cut_at_80_columns(
    path: list[str], command: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typer import rich_utils

    monkeypatch.setattr(rich_utils, "MAX_WIDTH", 80)
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert max(len(line) for line in result.output.splitlines()) <= 80
    text = " ".join(result.output.translate(BOX).split())
    for param in command.params:
        words = (getattr(param, "help", None) or "").replace("\\[", "[").split()
        missing = [w for w in words if w not in text]
        assert not missing, f"{' '.join(path)} {param.opts}: {missing} cut from the help"


def _help(*path: str) -> str:
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    return " ".join(result.output.translate(BOX).split())


def test_plan_help_shows_the_waypoint_schema_and_points_to_the_robot_example() -> None:
    text = _help("plan")
    for needle in ('"frame": "world"', '"position": [x, y, z]', '"mode": "ground"', "examples/robot.toml",
                   "--print-default-robot", "--px4-csv", "--mavlink", "--force", "frames apply"):  # fmt: skip
        assert needle in text, needle


def test_calibrate_help_says_where_hfov_comes_from_what_kappa_is_and_each_method() -> None:
    text = _help("calibrate")
    for needle in ("hfov.json", "κ = s_y / s_x", "measured_start.ply", "--strict", "--drop-nonfinite"):
        assert needle in text, needle
    from tadreamer.calibration import list_methods

    for method in list_methods():
        assert f"{method}" in text, method


def test_examples_robot_toml_is_the_printed_default_and_reads_back_as_the_defaults() -> None:
    from tadreamer.planning import RobotConfig, load_robot_config

    printed = runner.invoke(app, ["plan", "--print-default-robot"])
    assert printed.exit_code == 0
    example = ROOT / "examples" / "robot.toml"
    assert example.read_text(encoding="utf-8") == printed.stdout, (
        "examples/robot.toml is stale: tadreamer plan --print-default-robot > examples/robot.toml"
    )
    assert load_robot_config(example) == RobotConfig()


# --------------------------------------------------------------------------- README and docs


def _command_lines(markdown: Path) -> list[str]:
    """Every `tadreamer …` line of the shell blocks (continuations joined), without comments."""
    lines: list[str] = []
    in_shell = False
    pending = ""
    for raw in markdown.read_text(encoding="utf-8").splitlines():
        if raw.startswith("```"):
            in_shell = raw.strip() in ("```bash", "```sh", "```console", "```shell") and not in_shell
            continue
        if not in_shell:
            continue
        line = pending + raw.strip()
        if line.endswith("\\"):
            pending = line[:-1] + " "
            continue
        pending = ""
        line = line.removeprefix("$ ")
        if line.startswith("tadreamer "):
            lines.append(line)
    return lines


def _argv(line: str) -> list[str]:
    """The arguments of a documented command line: optional ``[...]`` groups and ``|`` choices are
    reduced to their first form, placeholders (``…``) kept as values."""
    line = re.sub(r"\s*#.*$", "", line)
    line = re.sub(r"\[(--[\w-]+)[^\]]*\]", lambda m: m.group(0)[1:-1].split("|")[0], line)
    line = re.sub(r"\s*(?:>|\|).*$", "", line)  # a redirect or a pipe after the command
    return shlex.split(line)[1:]


DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINES = [(doc, line) for doc in DOCUMENTS for line in _command_lines(doc)]


def test_the_documents_have_command_lines() -> None:
    readme = [line for doc, line in LINES if doc.name == "README.md"]
    assert len(readme) >= 15 and any("plan" in line for line in readme)


@pytest.mark.parametrize(("doc", "line"), LINES, ids=[f"{d.name}:{i}" for i, (d, _) in enumerate(LINES)])
def test_documented_command_lines_name_commands_and_options_that_exist(doc: Path, line: str) -> None:
    """Parsing with --help appended checks the command and every option name without running it."""
    argv = _argv(line)
    result = runner.invoke(app, [*argv, "--help"])
    assert result.exit_code == 0, f"{doc.name}: {line}\n{result.output}"
