"""`tadreamer mission --config` end to end (slow: one iteration of a simulated mission)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from tadreamer.cli import app

pytestmark = pytest.mark.slow


def test_one_iteration_writes_the_run_folder(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(
        '[run]\nout = "run"\n[mission]\nmax_iterations = 1\n[mission.sim]\nscenario = "notice"\nseed = 3\n'
    )
    result = CliRunner().invoke(app, ["mission", "--config", str(cfg), "-q"])
    assert result.exit_code == 1, result.output  # one iteration does not reach the goal: not a success
    assert "max_iterations (1) reached" in result.output and "Traceback" not in result.output
    run = tmp_path / "run"
    assert (run / "observation" / "observation.json").is_file()
    for name in ("iteration.json", "map.json", "calibration.json", "waypoints.json", "trajectory.json"):
        assert (run / "mission" / "iter-0" / name).is_file(), name
    executed = json.loads((run / "mission" / "executed.json").read_text())
    assert set(executed) == {"frame", "samples"} and executed["frame"] == "world"
    assert executed["samples"] and all(set(s) == {"t", "position", "mode"} for s in executed["samples"])
    assert {s["mode"] for s in executed["samples"]} <= {"ground", "air"}
    summary = json.loads((run / "mission" / "summary.json").read_text())
    assert summary["source"] == "sim" and summary["iterations"] == 1 and summary["status"] == "stop"
    assert json.loads((run / "mission" / "truth.json").read_text())["source"] == "sim"
    again = CliRunner().invoke(app, ["mission", "--config", str(cfg), "-q"])
    assert again.exit_code == 1 and "--force" in again.output  # nothing is replaced without --force
