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


def test_the_imagine_backends_of_the_run_config_imagine_for_the_loop(tmp_path):
    cfg = tmp_path / "run.toml"
    mission = '[run]\nout = "run"\n[mission]\nmax_iterations = 1\n[mission.sim]\nscenario = "notice"\n'
    cfg.write_text(mission + '[imagine.video]\nbackend = "nope"\n')
    bad = CliRunner().invoke(app, ["mission", "--config", str(cfg), "-q"])
    assert bad.exit_code != 0 and "imagine.video.backend: unknown video backend 'nope'" in bad.output
    assert "Traceback" not in bad.output and not (tmp_path / "run").exists()
    cfg.write_text(
        mission + '[imagine]\ncandidates = 1\n[imagine.video]\nbackend = "sim"\n'
        '[imagine.sim]\nwidth = 48\nheight = 36\nfps = 4\n[reconstruct]\nbackend = "sim"\n'
    )
    result = CliRunner().invoke(app, ["mission", "--config", str(cfg)])
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert "imagining through the config's [imagine] backends (simulated)" in result.output
    first = tmp_path / "run" / "mission" / "imagine-0"
    assert (first / "observation.png").is_file() and (first / "modes.json").is_file()
    summary = json.loads((tmp_path / "run" / "mission" / "summary.json").read_text())
    assert summary["imagination_source"] == "sim" and summary["videos"] == 1
    assert summary["reimagination"]["max"] == 2
