"""The package's import rules, read from the source tree (every import, also those inside functions).

Imports point down: cli → pipeline/experiments → stages → io → core. A stage never imports the
simulator or the experiments, and the simulator imports only the core and ``io``, so a stage's
behaviour cannot depend on simulated ground truth.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "tadreamer"

#: Modules every layer may import.
CORE = {"tadreamer", "tadreamer._deps", "tadreamer.errors", "tadreamer.frames", "tadreamer.types",
        "tadreamer.rays", "tadreamer.scaled_transform", "tadreamer.calibration_record",
        "tadreamer.robot_state"}  # fmt: skip
#: Stage packages: what the pipeline chains. None of them may see the simulator or the experiments.
STAGES = ("calibration", "planning", "imagine", "reconstruct", "report")
FORBIDDEN_FOR_STAGES = ("sim", "experiments", "cli", "pipeline", "backends")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every tadreamer module ``path`` imports, at any depth of its syntax tree."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return {name for name in found if name == "tadreamer" or name.startswith("tadreamer.")}


def _top(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


SOURCES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _known(names: set[str]) -> set[str]:
    """Keep module names (``from pkg import name`` also yields ``pkg.name``, which may be a symbol)."""
    packages = {n.rsplit(".", 1)[0] for n in SOURCES} | set(SOURCES)
    return {n for n in names if n in packages}


def test_the_rules_see_the_whole_package():
    assert len(SOURCES) > 50
    assert "tadreamer.experiments.table2" in SOURCES and "tadreamer.sim.imagination" in SOURCES


@pytest.mark.parametrize("stage", STAGES)
def test_a_stage_never_imports_the_simulator_or_the_experiments(stage):
    offenders = [
        f"{module} imports {name}"
        for module, path in SOURCES.items()
        if _top(module) == stage
        for name in _known(_imports(path))
        if _top(name) in FORBIDDEN_FOR_STAGES
    ]
    assert not offenders, offenders


def test_the_simulator_imports_only_the_core_and_io():
    offenders = [
        f"{module} imports {name}"
        for module, path in SOURCES.items()
        if _top(module) == "sim"
        for name in _known(_imports(path))
        if name not in CORE and _top(name) not in ("sim", "io")
    ]
    assert not offenders, offenders


def test_io_and_the_core_import_no_stage():
    offenders = [
        f"{module} imports {name}"
        for module, path in SOURCES.items()
        if module in CORE or _top(module) == "io"
        for name in _known(_imports(path))
        if name not in CORE and _top(name) != "io"
    ]
    assert not offenders, offenders


def test_the_rules_catch_a_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from tadreamer.sim.scenarios import get_scenario\n")
    assert "tadreamer.sim.scenarios" in _imports(bad)


#: Orchestration: sequences the stages, hashes, stores and decides; the numeric work is the stages'.
ORCHESTRATION = ("pipeline", "batch")
NUMERIC = ("numpy", "scipy", "open3d", "torch")


def _third_party(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found


def test_stage_logic_lives_only_in_the_stage_packages():
    # the pipeline and batch layers do no numeric work of their own (no array library): clouds,
    # calibration, depth errors and plans are computed by the stage packages' functions
    offenders = [
        f"{module} imports {name}"
        for module, path in SOURCES.items()
        if _top(module) in ORCHESTRATION
        for name in _third_party(path)
        if name in NUMERIC
    ]
    assert not offenders, offenders


#: The modules that decide on calibration warnings and attempts (geometric feedback).
FEEDBACK = ("tadreamer.pipeline.feedback", "tadreamer.pipeline.grounding")
TEXT_PARSING = {"startswith", "endswith", "partition", "rpartition", "split", "rsplit", "find", "rfind",
                "search", "match", "fullmatch", "findall"}  # fmt: skip


def _parses_text(path: Path) -> list[str]:
    """What in ``path`` reads a message's wording: the ``re`` module, a ``.message`` attribute,
    or a string-splitting or -matching method."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import) and any(a.name == "re" for a in node.names):
            found.append(f"line {node.lineno}: import re")
        elif isinstance(node, ast.ImportFrom) and node.module == "re":
            found.append(f"line {node.lineno}: from re import …")
        elif isinstance(node, ast.Attribute) and node.attr == "message":
            found.append(f"line {node.lineno}: .message")
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in TEXT_PARSING
        ):
            found.append(f"line {node.lineno}: .{node.func.attr}()")
    return found


@pytest.mark.parametrize("module", FEEDBACK)
def test_the_feedback_decides_on_codes_and_fields_never_on_message_text(module):
    assert not _parses_text(SOURCES[module]), _parses_text(SOURCES[module])


def test_the_text_rule_catches_a_regex_on_a_message(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import re\ndef axis(w):\n    return re.search('the ([xyz]) scale', w.message)\n")
    assert len(_parses_text(bad)) == 3


def test_the_mission_loop_never_imports_the_simulator():
    """The loop talks to a World Protocol; which world it is (sim, a bag, a robot) is not its business."""
    offenders = [
        f"{module} imports {name}"
        for module, path in SOURCES.items()
        if _top(module) == "mission"
        for name in _known(_imports(path))
        if _top(name) in ("sim", "experiments", "cli", "pipeline")
    ]
    assert "tadreamer.mission.loop" in SOURCES
    assert not offenders, offenders


#: Private names one module still imports from another, to be made public where they live (issue 22
#: folded io.bag_replay's). A new entry needs a reason; a fixed one must leave this list.
PRIVATE_IMPORTS_LEFT = {
    ("tadreamer.cli.replay", "tadreamer.cli.extract"): {"_check_numbers", "_seven_numbers"},
    ("tadreamer.report.mission", "tadreamer.report.html"): {"_CSS", "_e", "_img", "_num", "_table", "_yes"},
}


def _private_imports(path: Path) -> dict[str, set[str]]:
    """The ``_private`` names ``path`` imports from other tadreamer modules, by module."""
    found: dict[str, set[str]] = {}
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("tadreamer"):
            names = {a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")}
            if names:
                found.setdefault(node.module, set()).update(names)
    return found


def test_a_module_imports_only_public_names_of_another():
    found = {
        (module, source): names
        for module, path in SOURCES.items()
        for source, names in _private_imports(path).items()
    }
    assert found == PRIVATE_IMPORTS_LEFT
