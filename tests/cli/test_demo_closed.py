"""`tadreamer demo --loop closed|open`: the closed-loop demo writes the mission's run folder with
its report and the ground-truth verdict, fails in two lines, and never replaces what it did not
write; `--loop open` (the default) stays the one-shot pipeline."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from tadreamer.cli import app

runner = CliRunner()


def test_a_bad_loop_and_rerun_with_the_closed_loop_are_one_line_errors(tmp_path):
    for args, named in (
        (["--loop", "sideways"], "--loop must be closed or open, got 'sideways'"),
        (["--loop", "closed", "--rerun"], "--rerun"),
    ):
        result = runner.invoke(app, ["demo", "--out", str(tmp_path / "d"), *args])
        assert result.exit_code != 0 and named in result.output, result.output
        assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "d").exists()  # nothing was written


def test_the_closed_loop_demo_refuses_a_folder_it_did_not_write(tmp_path):
    mine = tmp_path / "d"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    result = runner.invoke(app, ["demo", "--loop", "closed", "--out", str(mine)])
    assert result.exit_code != 0 and "--out" in result.output and "Traceback" not in result.output
    assert (mine / "notes.txt").read_text() == "keep me"


@pytest.mark.slow
def test_the_closed_loop_demo_writes_the_mission_and_its_report_and_states_the_verdict(tmp_path):
    out = tmp_path / "d"
    result = runner.invoke(app, ["demo", "--loop", "closed", "--scenario", "red-box-1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "effective config" not in result.output  # quiet by default (#22)
    lines = result.output.splitlines()
    assert lines[0].startswith("mission (closed loop, red-box-1, seed 0): at the goal")
    assert any(line.startswith("ground truth (simulated): ") for line in lines)
    summary = json.loads((out / "mission" / "summary.json").read_text())
    assert summary["source"] == "sim" and summary["status"] == "reached" and summary["seed"] == 0
    assert {"reached", "collision_free", "modes_ok", "goal_error_m"} <= set(summary["judge"])
    word = "REACHED" if summary["judge"]["success"] else ""
    assert f"ground truth (simulated): {word}" in result.output
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "Mission (closed loop)" in html and "Ground truth (simulation)" in html
    assert (out / "observation" / "observation.json").is_file() and (out / "mission" / "truth.json").is_file()
    args = ["demo", "--loop", "closed", "--scenario", "red-box-1", "--out", str(out), "-q"]
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output  # its own folder is made again from the seed
    assert json.loads((out / "mission" / "summary.json").read_text())["iterations"] == summary["iterations"]


@pytest.mark.slow
def test_a_closed_loop_demo_that_stops_short_fails_in_two_lines(tmp_path, monkeypatch):
    import tadreamer.mission

    real = tadreamer.mission.MissionConfig
    monkeypatch.setattr(tadreamer.mission, "MissionConfig", lambda: real(max_iterations=1))
    out = tmp_path / "d"
    result = runner.invoke(app, ["demo", "--loop", "closed", "--scenario", "notice", "--out", str(out)])
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 2, lines
    assert lines[0] == "error: mission failed: max_iterations (1) reached"
    assert "summary.json" in lines[1] and "report.html" in lines[1]
    assert (out / "report.html").is_file()  # the details are in the files
