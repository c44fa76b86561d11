"""The whole pipeline on a tiny simulated scenario: layout, frames, resume, interruption, keys."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tadreamer.errors import InputFileError
from tadreamer.frames import Frame
from tadreamer.io.observation import read_observation
from tadreamer.io.trajectory import read_trajectory
from tadreamer.io.waypoints import read_waypoints
from tadreamer.pipeline import PipelineError, run_pipeline

pytestmark = pytest.mark.slow

STAGES = ["observation", "imagine", "reconstruct", "calibrate", "plan", "report"]


def _manifest(run: Path) -> dict:
    return json.loads((run / "run.json").read_text())


def test_a_run_writes_the_run_directory_of_the_design(tiny):
    run = tiny.run
    assert tiny.result.status == "ok" and tiny.result.simulated
    for rel in (
        "observation/frames/000000.png", "observation/frames.json", "observation/camera.json",
        "observation/measured.ply", "observation/observation.json", "observation/instruction.txt",
        "imagine/prompt.json", "imagine/round-1/candidate-1.mp4", "imagine/round-1/candidate-1.json",
        "imagine/selection.json", "imagine/modes.json", "reconstruct/imagined.ply",
        "reconstruct/waypoints.json", "reconstruct/frames.npz", "reconstruct/hfov.json",
        "calibrate/calibration.json", "calibrate/waypoints.json", "calibrate/metrics.json",
        "plan/trajectory.json", "plan/trajectory.csv", "report.html", "run.json",
    ):  # fmt: skip
        assert (run / rel).is_file(), rel
    m = _manifest(run)
    assert m["status"] == "ok" and m["error"] is None and m["simulated"] is True
    assert list(m["stages"]) == STAGES
    for name in STAGES:
        entry = m["stages"][name]
        assert entry["status"] == "ok" and entry["seconds"] >= 0 and entry["outputs"], name
    assert set(m["stages"]["calibrate"]["inputs"]) >= {"imagined", "measured", "options"}
    assert m["versions"]["tadreamer"] and m["backends_used"]["vlm"]["backend"] == "sim"
    assert m["spend"]["generations"] == 2 and m["config"]["imagine"]["candidates"] == 2
    assert m["decisions"][-1]["decision"] == "accepted"
    assert m["result"]["trajectory"] == "plan/trajectory.json"
    # the progress events: every stage started and finished, each candidate reported
    kinds = [(e.kind, e.stage) for e in tiny.events if e.kind in ("start", "done")]
    assert [s for k, s in kinds if k == "done"] == STAGES
    assert sum(1 for e in tiny.events if e.kind == "imagine" and e.imagine.kind == "judged") == 2


def test_calibration_works_in_start_and_the_plan_in_world(tiny):
    obs = read_observation(tiny.run / "observation")
    start = read_waypoints(tiny.run / "calibrate" / "waypoints.json")
    world = read_waypoints(tiny.run / "plan" / "waypoints.json")
    assert start.frame is Frame.START and world.frame is Frame.WORLD
    expected = start.positions @ obs.T_world_start[:3, :3].T + obs.T_world_start[:3, 3]
    np.testing.assert_allclose(world.positions, expected, atol=1e-9)
    # issue 21: the calibrated waypoints state their bound, and the rigid move to world keeps it
    assert np.all(start.uncertainties > 0)
    np.testing.assert_array_equal(world.uncertainties, start.uncertainties)
    assert not np.allclose(obs.T_world_start, np.eye(4))  # the scenario's start is not the world origin
    doc = read_trajectory(tiny.run / "plan" / "trajectory.json")
    # the trajectory starts where the robot stands: the world position of the first camera
    assert np.linalg.norm(doc.trajectory.position[0, :2] - obs.T_world_start[:2, 3]) < 0.5
    assert {m.value for m in doc.trajectory.modes} == {"ground", "air"}  # notice: take off, fly, land


def test_resume_unchanged_skips_every_stage(tiny, copy_run):
    run = copy_run()
    events: list = []
    result = run_pipeline(tiny.config(tiny.source, run), resume=True, on_event=events.append)
    assert result.status == "ok"
    assert [e.stage for e in events if e.kind == "skip"] == STAGES
    assert not [e for e in events if e.kind == "start"]
    assert [row[1] for row in result.stages] == ["skipped"] * len(STAGES)


def test_a_changed_instruction_reruns_imagine_and_what_its_outputs_change(tiny, copy_run):
    run = copy_run()
    events: list = []
    config = tiny.config(tiny.source, run, **{"observation.instruction": "Fly to the notice board."})
    run_pipeline(config, resume=True, on_event=events.append)
    prompt = json.loads((run / "imagine" / "prompt.json").read_text())
    assert prompt["instruction"] == "Fly to the notice board."
    # the sim candidates do not depend on the words: the selected video and its modes come out
    # byte-identical, so the stages after imagine find their inputs unchanged
    assert [e.stage for e in events if e.kind == "done"] == ["imagine", "report"]
    assert [e.stage for e in events if e.kind == "skip"] == [
        "observation",
        "reconstruct",
        "calibrate",
        "plan",
    ]


def test_a_changed_imagine_seed_reruns_imagine_onward(tiny, copy_run):
    run = copy_run()
    events: list = []
    run_pipeline(tiny.config(tiny.source, run, **{"imagine.seed": 7}), resume=True, on_event=events.append)
    assert [e.stage for e in events if e.kind == "skip"] == ["observation"]
    assert [e.stage for e in events if e.kind == "done"] == STAGES[1:]
    assert json.loads((run / "imagine" / "imagine.json").read_text())["config"]["seed"] == 7


def test_a_changed_planner_option_reruns_only_the_plan(tiny, copy_run):
    run = copy_run()
    events: list = []
    robot = {"radius": 0.2, "ride_height": 0.25, "body_height": 0.4, "ground": {"max_speed": 0.5}}
    run_pipeline(
        tiny.config(tiny.source, run, **{"plan.robot_table": robot}), resume=True, on_event=events.append
    )
    assert [e.stage for e in events if e.kind == "done"] == ["plan", "report"]
    assert read_trajectory(run / "plan" / "trajectory.json").robot["ground"]["max_speed"] == 0.5


def test_an_edited_artifact_stops_the_resume_naming_it(tiny, copy_run):
    run = copy_run()
    edited = run / "calibrate" / "metrics.json"
    edited.write_text(edited.read_text().replace('"frame"', '"frme"'))
    before = edited.read_bytes()
    with pytest.raises(PipelineError, match=r"calibrate/metrics\.json: changed since this run's 'calibrate'"):
        run_pipeline(tiny.config(tiny.source, run), resume=True)
    assert edited.read_bytes() == before  # not regenerated over


def test_a_file_dropped_into_a_stage_folder_is_never_replaced(tiny, copy_run):
    run = copy_run()
    mine = run / "plan" / "notes.txt"
    mine.write_text("mine")
    robot = {"radius": 0.2, "ride_height": 0.25, "body_height": 0.4, "ground": {"max_speed": 0.6}}
    with pytest.raises(PipelineError, match=r"plan/notes\.txt: was not written by this run's 'plan' stage"):
        run_pipeline(tiny.config(tiny.source, run, **{"plan.robot_table": robot}), resume=True)
    assert mine.read_text() == "mine"


def test_an_interrupt_keeps_what_finished_and_resume_continues(tiny, tmp_path, monkeypatch):
    import tadreamer.planning

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tadreamer.planning, "plan", interrupted)
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(tiny.config(tiny.source, run))
    m = _manifest(run)
    assert m["status"] == "interrupted"
    assert [m["stages"][s]["status"] for s in STAGES[:4]] == ["ok"] * 4
    assert m["stages"]["plan"]["status"] == "interrupted"
    assert (run / "calibrate" / "calibration.json").is_file() and not (run / "plan").exists()
    monkeypatch.undo()
    events: list = []
    result = run_pipeline(tiny.config(tiny.source, run), resume=True, on_event=events.append)
    assert result.status == "ok"
    assert [e.stage for e in events if e.kind == "done"] == ["plan", "report"]


def test_keys_in_the_environment_never_reach_the_run_folder(tiny, tmp_path, monkeypatch):
    keys = {"OPENAI_API_KEY": "sk-fake-openai-4c9e1b", "DASHSCOPE_API_KEY": "sk-fake-dashscope-77aa20"}
    for name, value in keys.items():
        monkeypatch.setenv(name, value)
    monkeypatch.chdir(tmp_path)  # and a run folder given relative to the working folder
    # the sim VLM stated explicitly (a set OPENAI_API_KEY would otherwise select the openai backend)
    run_pipeline(tiny.config(tiny.source, Path("run"), **{"imagine.vlm.key_env": "OPENAI_API_KEY"}))
    run = tmp_path / "run"
    assert _manifest(run)["stages"]["report"]["status"] == "ok" and (run / "report.html").is_file()
    files = [p for p in run.rglob("*") if p.is_file()]
    assert len(files) > 20
    for path in files:
        data = path.read_bytes()
        for value in keys.values():
            assert value.encode() not in data, path


def test_a_non_empty_folder_needs_resume(tiny, tmp_path):
    with pytest.raises(InputFileError, match="exists and is not empty; pass --resume"):
        run_pipeline(tiny.config(tiny.source, tiny.run))
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.txt").write_text("x")
    with pytest.raises(InputFileError, match=r"not a run folder \(no run.json\)"):
        run_pipeline(tiny.config(tiny.source, other), resume=True)


def test_a_failed_stage_is_reported_with_the_report_written(tiny, tmp_path, monkeypatch):
    """A stage that fails (a bad config value cannot: it is refused before the first stage)."""
    from tadreamer.errors import ValidationError

    def magic(*args, **kwargs):
        raise ValidationError("magic: the solver refused these clouds")

    monkeypatch.setattr("tadreamer.calibration.stage.calibrate", magic)
    run = tmp_path / "run"
    bad = tiny.config(tiny.source, run)
    with pytest.raises(PipelineError, match=r"failed: .*magic.*report: .*report\.html"):
        run_pipeline(bad)
    m = _manifest(run)
    assert m["status"] == "failed" and "magic" in m["error"]
    assert m["stages"]["calibrate"]["status"] == "failed" and m["stages"]["imagine"]["status"] == "ok"
    assert "magic" in (run / "report.html").read_text()
