"""The batch spec: what it expands into, and a bad spec refused in one line naming the file,
before anything is written."""

from __future__ import annotations

from pathlib import Path

import pytest

from tadreamer.batch import load_spec
from tadreamer.errors import ConfigError, InputFileError

from .conftest import RUN_NAMES, TINY_SPEC, invoke, write_tiny_spec

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "batch.toml"


def test_the_example_spec_expands_into_its_five_runs():
    spec = load_spec(EXAMPLE)
    assert [r.name for r in spec.runs] == [
        "red-box-seed0",
        "red-box-seed1",
        "kfc",
        "notice-i1-seed0",
        "notice-i2-seed0",
    ]  # fmt: skip  ([[runs]] first, then [[product]], each in file order)
    assert spec.budget_videos == 40 and spec.cpus_per_run == 1.0
    kfc = spec.runs[2]
    assert kfc.overrides == {"imagine.candidates": 2, "report.html": True, "plan.modes": "strict"}
    notice = spec.runs[3:]
    assert [r.instruction for r in notice] == [
        "Go to the notice board.",
        "Stop in front of the notice board.",
    ]
    assert {r.seed for r in spec.runs[:2]} == {0, 1}


def test_the_tiny_spec_and_list(tmp_path):
    spec_path = write_tiny_spec(tmp_path)
    spec = load_spec(spec_path)
    assert [r.name for r in spec.runs] == RUN_NAMES
    assert spec.runs[0].kind == "observation" and spec.runs[0].source == str(tmp_path / "broken")
    assert spec.runs[1].sim["width"] == 48 and spec.runs[1].overrides["calibrate.method"] == "global-median"
    config = spec.runs[1].run_config(tmp_path / "out")
    assert config.imagine.config.seed == 0 and config.calibrate.method == "global-median"
    listed = invoke("batch", str(spec_path), "--list")
    assert listed.exit_code == 0, listed.output
    assert [line.split("\t")[0] for line in listed.output.splitlines()] == RUN_NAMES
    assert not (tmp_path / "out").exists()


def test_a_product_expands_every_combination(tmp_path):
    (tmp_path / "batch.toml").write_text(
        '[[product]]\nname = "{scenario}-i{instruction}-s{seed}"\nscenario = ["notice", "kfc"]\n'
        'instruction = ["Go.", "Stop."]\nseeds = [0, 1]\n',
        encoding="utf-8",
    )
    names = [r.name for r in load_spec(tmp_path / "batch.toml").runs]
    assert len(names) == 8 and names[0] == "notice-i1-s0" and names[-1] == "kfc-i2-s1"


BAD = [
    ("invalid TOML", "[[runs]\nname = 1", "invalid TOML"),
    ("unknown table", "[stuff]\nx = 1\n" + TINY_SPEC, "unknown table [stuff]"),
    ("unknown key", TINY_SPEC.replace('name = "broken"', 'name = "broken"\ncolour = "red"'),
     "colour: unknown key"),
    ("no runs", "[batch]\nbudget_videos = 3\n", "lists no runs"),
    ("two sources", TINY_SPEC.replace('name = "broken"', 'name = "broken"\nscenario = "kfc"'),
     "exactly one source"),
    ("unknown scenario", TINY_SPEC.replace('scenario = "notice"', 'scenario = "atlantis"'),
     "unknown scenario 'atlantis'"),
    ("unknown override", TINY_SPEC.replace('"imagine.candidates"', '"imagine.candidatez"'),
     "unknown override 'imagine.candidatez'"),
    ("override of the wrong type",
     TINY_SPEC.replace('"imagine.candidates" = 2', '"imagine.candidates" = "x"'),
     "override imagine.candidates must be an integer"),
    ("an override the batch sets", TINY_SPEC.replace('"imagine.candidates" = 2', '"imagine.seed" = 2'),
     "is set by the batch; use seeds"),
    ("repeated names", TINY_SPEC.replace('name = "broken"', 'name = "notice-seed0"'), "run names repeat"),
    ("a negative seed", TINY_SPEC.replace("seeds = [0, 1]", "seeds = [-1]"), "seeds must be integers >= 0"),
    ("a bad budget", "[batch]\nbudget_videos = 0\n" + TINY_SPEC, "batch.budget_videos: must be >= 1"),
    ("a missing observation", TINY_SPEC.replace('observation = "broken"', 'observation = "nowhere"'),
     "not found"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "expect"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_spec_is_one_line_naming_the_file_and_nothing_is_written(tmp_path, text, expect):
    write_tiny_spec(tmp_path)
    spec = tmp_path / "batch.toml"
    spec.write_text(text, encoding="utf-8")
    with pytest.raises((ConfigError, InputFileError)):
        load_spec(spec)
    out = tmp_path / "out"
    result = invoke("batch", str(spec), "--out", str(out), "--workers", "1")
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    assert expect in lines[0] and ("batch.toml" in lines[0] or "nowhere" in lines[0]), lines[0]
    assert "Traceback" not in result.output and not out.exists()


def test_a_missing_spec_and_a_missing_out_are_named(tmp_path):
    result = invoke("batch", str(tmp_path / "none.toml"), "--out", str(tmp_path / "out"))
    assert result.exit_code == 1 and "none.toml" in result.output and "not found" in result.output
    spec = write_tiny_spec(tmp_path)
    result = invoke("batch", str(spec))
    assert result.exit_code != 0 and "--out" in result.output
    assert not (tmp_path / "out").exists()


def test_an_out_folder_with_other_files_is_refused(tmp_path):
    spec = write_tiny_spec(tmp_path / "spec")
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("mine", encoding="utf-8")
    result = invoke("batch", str(spec), "--out", str(out), "--workers", "1")
    assert result.exit_code == 1 and "not a batch folder" in result.output
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
