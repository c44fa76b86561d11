"""`tadreamer demo [--loop closed|open]`: the closed loop is the default; it writes the mission's run
folder with its report and ends with the ground-truth verdict and exit 0 whether the goal was
reached or missed (`tadreamer mission` keeps exit 1 for a miss); it never replaces what it did not
write; `--loop open` keeps the paper's one-shot pipeline."""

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
    result = runner.invoke(app, ["demo", "--out", str(mine)])
    assert result.exit_code != 0 and "--out" in result.output and "Traceback" not in result.output
    assert (mine / "notes.txt").read_text() == "keep me"


@pytest.mark.slow
def test_the_closed_loop_demo_writes_the_mission_and_its_report_and_states_the_verdict(tmp_path):
    out = tmp_path / "d"
    result = runner.invoke(app, ["demo", "--scenario", "red-box-1", "--out", str(out)])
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


def test_the_demo_runs_the_closed_loop_by_default_and_open_on_request(tmp_path, monkeypatch):
    import tadreamer.cli.demo
    import tadreamer.cli.demo_closed

    calls: list[tuple[str, object]] = []
    monkeypatch.setattr(
        tadreamer.cli.demo_closed, "closed_demo", lambda name, target, **kw: calls.append(("closed", target))
    )
    monkeypatch.setattr(
        tadreamer.cli.demo, "open_demo", lambda name, target, seed, **kw: calls.append(("open", target))
    )
    monkeypatch.chdir(tmp_path)
    for args in ([], ["--loop", "open"], ["--scenario", "kfc"], ["--loop", "open", "--scenario", "kfc"]):
        result = runner.invoke(app, ["demo", *args])
        assert result.exit_code == 0, result.output
    assert [(loop, str(target)) for loop, target in calls] == [
        ("closed", "runs/demo-red-box-2"),
        ("open", "runs/demo-red-box-2-open"),
        ("closed", "runs/demo-kfc"),
        ("open", "runs/demo-kfc-open"),
    ]
    help_text = runner.invoke(app, ["demo", "--help"], env={"COLUMNS": "200"}).output
    assert "By default the closed loop" in help_text and "--loop open runs the paper's one-shot" in help_text


def test_the_closed_demo_points_a_one_shot_run_folder_to_loop_open(tmp_path):
    run = tmp_path / "d"
    run.mkdir()
    (run / "run.json").write_text("{}")
    result = runner.invoke(app, ["demo", "--out", str(run)])
    assert result.exit_code != 0 and "Traceback" not in result.output
    assert "holds a one-shot demo run (run.json): resume it with --loop open" in result.output
    assert len(result.output.strip().splitlines()) == 1 and (run / "run.json").read_text() == "{}"


@pytest.mark.slow
def test_a_closed_loop_demo_that_stops_short_ends_with_its_verdict_and_exit_0(tmp_path, monkeypatch):
    import tadreamer.mission

    real = tadreamer.mission.MissionConfig
    monkeypatch.setattr(tadreamer.mission, "MissionConfig", lambda: real(max_iterations=1))
    out = tmp_path / "d"
    result = runner.invoke(app, ["demo", "--scenario", "notice", "--out", str(out)])
    assert result.exit_code == 0, result.output  # a miss is the demo's answer, not an error (as --loop open)
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert lines[0].startswith(
        "mission (closed loop, notice, seed 0): stopped: max_iterations (1) reached; 1 "
    )
    assert lines[1] == f"report: {out / 'report.html'}" and (out / "report.html").is_file()
    assert "ground truth (simulated): MISSED" in lines and "error" not in result.output
    summary = json.loads((out / "mission" / "summary.json").read_text())
    assert summary["status"] != "reached" and summary["judge"]["success"] is False
