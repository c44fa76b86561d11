"""`tadreamer imagine` end to end with the sim backends (tiny camera), and its error paths."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from tadreamer.cli import app

runner = CliRunner()
SMALL = "[imagine.sim]\nwidth = 48\nheight = 36\nfps = 4\n"


@pytest.fixture
def small_config(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


@pytest.fixture(autouse=True)
def _no_keys(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("DASHSCOPE_API_KEY", raising=False)
    monkeypatch.setenv("TADREAMER_CACHE_DIR", "/nonexistent/tadreamer-cache-must-not-be-used")


def _imagine(*args, first_frame, out, config=None):
    base = ["imagine", "--image", str(first_frame), "--instruction", "fly to the sign", "--out", str(out)]
    if config is not None:
        base += ["--config", str(config)]
    return runner.invoke(app, [*base, *args])


@pytest.mark.slow
def test_sim_run_end_to_end(tmp_path, first_frame, small_config):
    out = tmp_path / "run"
    result = _imagine(
        "--video-backend", "sim", "--scenario", "kfc", "--candidates", "2", "--seed", "0",
        first_frame=first_frame, out=out, config=small_config,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "note: using the sim VLM" in result.output  # implied, and said loudly
    assert "(simulated: sim backends, not a model's output)" in result.output
    assert (
        "round 1     0/2 valid (newly introduced actor (sim judge: ground-truth label) ×2)" in result.output
    )
    assert "round 2     2/2 valid; fix: No people or moving objects." in result.output
    selection = json.loads((out / "selection.json").read_text())
    assert set(selection) == {"round", "candidate", "video", "reason", "source"}
    assert selection["source"] == "sim"
    assert (out / selection["video"]).is_file()
    modes = json.loads((out / "modes.json").read_text())
    assert modes["segments"] == [{"takeoff_s": 1.25, "land_s": None}]
    record = json.loads((out / "imagine.json").read_text())
    assert record["simulated"] is True and record["config"]["candidates"] == 2
    assert json.loads((out / "prompt.json").read_text())["simulated"] is True
    for r in (1, 2):
        for j in (1, 2):
            cand = json.loads((out / f"round-{r}/candidate-{j}.json").read_text())
            assert cand["seed"] >= 0 and cand["task_id"].startswith("sim-kfc-")
            assert set(cand["verdict"]) == {"valid", "violations"}


def test_a_non_empty_output_needs_force_and_force_replaces_only_our_files(
    tmp_path, first_frame, small_config
):
    out = tmp_path / "run"
    (out / "round-3").mkdir(parents=True)
    (out / "round-3" / "candidate-9.mp4").write_bytes(b"stale")
    (out / "round-3" / "candidate-9.task.json").write_text("{}")
    (out / "notes.txt").write_text("mine")
    args = ("--video-backend", "sim", "--scenario", "notice", "--candidates", "1")
    refused = _imagine(*args, first_frame=first_frame, out=out, config=small_config)
    assert refused.exit_code == 1
    assert "exists and is not empty; pass --force to replace it" in refused.output
    assert "Traceback" not in refused.output
    done = _imagine(*args, "--force", first_frame=first_frame, out=out, config=small_config)
    assert done.exit_code == 0, done.output
    assert not (out / "round-3" / "candidate-9.mp4").exists()  # stale artifact gone
    assert (out / "round-3" / "candidate-9.task.json").exists()  # resumable task state kept
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "round-1" / "candidate-1.mp4").is_file()


def test_all_rounds_exhausted_exits_1_with_one_line_and_keeps_artifacts(tmp_path, first_frame, small_config):
    out = tmp_path / "run"
    result = _imagine(
        "--video-backend", "sim", "--scenario", "red-box-2", "--candidates", "1", "--max-rounds", "1",
        first_frame=first_frame, out=out, config=small_config,
    )  # fmt: skip
    assert result.exit_code == 1
    assert "error: no valid candidate in 1 round(s) (unexpected object motion" in result.output
    assert "Traceback" not in result.output
    assert (out / "round-1" / "candidate-1.mp4").is_file()
    assert json.loads((out / "imagine.json").read_text())["status"] == "failed"


def test_budget_stops_before_the_next_round(tmp_path, first_frame, small_config):
    result = _imagine(
        "--video-backend", "sim", "--scenario", "kfc", "--candidates", "2", "--budget-videos", "2",
        first_frame=first_frame, out=tmp_path / "run", config=small_config,
    )  # fmt: skip
    assert result.exit_code == 1
    assert "budget of 2 generated videos spent before round 2" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--vlm-backend", "sim"], "--vlm-backend: the sim VLM judges from the ground truth"),
        (["--video-backend", "sim"], "imagine.sim.scenario: the sim backends need a scenario (--scenario"),
        (["--scenario", "kfc"], "--scenario: applies only to the sim backends"),
        (["--video-backend", "cinema"], "--video-backend: unknown video backend 'cinema'; choose one of"),
        (
            ["--vlm-backend", "openai", "--video-backend", "sim", "--scenario", "kfc"],
            "set the environment variable OPENAI_API_KEY",
        ),
        (
            [
                "--vlm-backend",
                "openai",
                "--vlm-key-env",
                "MY_VLM_KEY",
                "--video-backend",
                "sim",
                "--scenario",
                "kfc",
            ],
            "set the environment variable MY_VLM_KEY",
        ),
        (["--video-backend", "sim", "--scenario", "moon"], "unknown scenario 'moon'"),
        (
            ["--video-backend", "diffusers", "--vlm-backend", "openai"],
            "imagine.video.model: the diffusers video backend needs a local pipeline folder (--video-model",
        ),
    ],
)
def test_bad_backend_choices_are_one_clear_line(tmp_path, first_frame, args, message):
    out = tmp_path / "run"
    result = _imagine(*args, first_frame=first_frame, out=out)
    assert result.exit_code == 1, result.output
    assert message in " ".join(result.output.split())
    assert "Traceback" not in result.output
    assert not (out / "imagine.json").exists()


def test_a_key_in_the_environment_means_no_implied_sim_vlm(tmp_path, first_frame, monkeypatch):
    from tadreamer.cli.imagine import _choose_backends
    from tadreamer.imagine.config import read_config_file

    flags = dict.fromkeys(
        ("vlm_backend", "vlm_base_url", "vlm_model", "vlm_key_env", "video_base_url", "video_model"), None
    )
    settings = read_config_file(None)
    choice = _choose_backends(settings, **flags, video_backend="sim", scenario="kfc")
    assert (choice.vlm, choice.implied_sim) == ("sim", True)
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test")
    choice = _choose_backends(settings, **flags, video_backend="sim", scenario="kfc")
    assert (choice.vlm, choice.implied_sim) == ("openai", False)


def test_missing_image_is_one_line(tmp_path):
    result = runner.invoke(
        app,
        [
            "imagine",
            "--image",
            str(tmp_path / "none.png"),
            "--instruction",
            "go",
            "--out",
            str(tmp_path / "o"),
            "--video-backend",
            "sim",
            "--scenario",
            "kfc",
        ],
    )
    assert result.exit_code == 1
    assert "none.png: image not found" in result.output


def test_frames_folder_with_stamps(tmp_path, first_frame, small_config):
    frames = first_frame.parent
    (frames.parent / "frames.json").write_text(json.dumps({"frames": [{"file": "obs/000000.png", "t": 0.0}]}))
    result = _imagine(
        "--frames", str(frames), "--video-backend", "sim", "--scenario", "notice", "--candidates", "1",
        first_frame=first_frame, out=tmp_path / "run", config=small_config,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "run" / "imagine.json").read_text())
    assert record["observation_frames"] == [str(first_frame)]
    empty = tmp_path / "empty"
    empty.mkdir()
    bad = _imagine("--frames", str(empty), "--video-backend", "sim", "--scenario", "notice",
                   first_frame=first_frame, out=tmp_path / "run2")  # fmt: skip
    assert bad.exit_code == 1 and "contains no PNG/JPEG/WebP frames" in bad.output


def test_help_names_the_contract_and_the_key_variable():
    result = runner.invoke(app, ["imagine", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    for flag in (
        "--image",
        "--frames",
        "--instruction",
        "--out",
        "--vlm-base-url",
        "--vlm-model",
        "--video-backend",
        "--video-base-url",
        "--video-model",
        "--candidates",
        "--max-rounds",
        "--seed",
        "--vlm-key-env",
        "--no-cache",
        "--budget-videos",
        "--config",
        "--scenario",
    ):
        assert flag in text, flag
    assert "OPENAI_API_KEY" in text and "dashscope|diffusers|sim" in text


@pytest.mark.parametrize("terminal", [True, False])
def test_progress_lines_per_candidate_only_on_a_terminal(monkeypatch, terminal):
    import io

    from rich.console import Console

    import tadreamer.cli.imagine as cli_imagine
    from tadreamer.imagine.records import ImagineEvent

    buffer = io.StringIO()
    monkeypatch.setattr(cli_imagine, "err_console", Console(file=buffer, force_terminal=terminal, width=120))
    with cli_imagine._Progress() as progress:
        for event in (
            ImagineEvent("round", 1, message="2 candidates"),
            ImagineEvent("generating", 1, 1, "seed 7"),
            ImagineEvent("generating", 1, 2, "seed 9"),
            ImagineEvent("generated", 1, 1, "5.0 s video"),
            ImagineEvent("judged", 1, 1, "valid"),
            ImagineEvent("generated", 1, 2, "5.0 s video"),
            ImagineEvent("judged", 1, 2, "scene cut"),
            ImagineEvent("selected", 1, 1, "the only valid one"),
        ):
            progress.event(event)
    text = buffer.getvalue()
    if terminal:
        assert "round 1: 2 candidates" in text and "round 1 candidate 1: valid" in text
        assert "round 1 candidate 2: scene cut" in text and "selected: the only valid one" in text
    else:
        assert text == ""


@pytest.mark.slow
def test_resume_continues_an_interrupted_run_and_keeps_what_finished(tmp_path, first_frame, small_config):
    args = ("--video-backend", "sim", "--scenario", "kfc", "--candidates", "2", "--seed", "0")
    fresh = _imagine(*args, "--resume", first_frame=first_frame, out=tmp_path / "run", config=small_config)
    assert fresh.exit_code == 0, fresh.output  # --resume on an OUT that does not exist: afresh
    out = tmp_path / "run"
    selection = json.loads((out / "selection.json").read_text())
    for name in ("imagine.json", "selection.json", "modes.json", "round-2/candidate-2.json"):
        (out / name).unlink()  # killed before round 2's second verdict was written
    resumed = _imagine(*args, "--resume", first_frame=first_frame, out=out, config=small_config)
    assert resumed.exit_code == 0, resumed.output
    assert "4 videos (20 s generated)" in fresh.output
    assert "(5 s generated)" in resumed.output  # one candidate generated again, three kept
    assert json.loads((out / "selection.json").read_text()) == selection
    both = _imagine(*args, "--resume", "--force", first_frame=first_frame, out=out, config=small_config)
    assert (
        both.exit_code == 1
        and "--force replaces OUT's imagine files and --resume continues them" in both.output
    )
