"""The pipeline's parts without a whole run: the config file and flags, the backend choice, the
grounding rules, the observation from images and a cloud, and the CLI's one-line errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from tadreamer.calibration_record import CalibrationWarning, WarningCode
from tadreamer.cli import app
from tadreamer.errors import ConfigError, InputFileError
from tadreamer.frames import Frame
from tadreamer.io.clouds import write_cloud
from tadreamer.pipeline import load_run_config
from tadreamer.pipeline.backends import choose_backends
from tadreamer.pipeline.config import RunConfig
from tadreamer.pipeline.feedback import assess
from tadreamer.types import Mode, PointCloud, Waypoints

runner = CliRunner()


def _write(tmp_path, text):
    path = tmp_path / "run.toml"
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- config


def test_the_config_file_reads_every_table_with_paths_relative_to_it(tmp_path):
    path = _write(
        tmp_path,
        """
[run]
out = "runs/a"
[observation]
folder = "obs"
instruction = "go to the red box"
[imagine]
candidates = 3
[imagine.video]
backend = "sim"
[imagine.sim]
scenario = "kfc"
width = 64
[reconstruct]
backend = "sim"
interval_s = 0.5
[calibrate]
method = "isotropic"
[calibrate.options.warnings]
min_overlap = 0.2
[feedback]
corrective_rounds = 0
max_rmse_m = 0.3
[plan.robot]
radius = 0.25
[report]
html = false
""",
    )
    config = load_run_config(path)
    assert config.out == tmp_path / "runs" / "a" and config.observation.folder == tmp_path / "obs"
    assert config.observation.instruction == "go to the red box"
    assert config.imagine.config.candidates == 3 and config.imagine.section("sim")["width"] == 64
    assert config.reconstruct.backend == "sim" and config.calibrate.method == "isotropic"
    assert config.calibrate.options == {"warnings": {"min_overlap": 0.2}}
    assert config.feedback.corrective_rounds == 0 and config.feedback.max_rmse_m == 0.3
    assert config.plan.robot_table == {"radius": 0.25} and config.report.html is False
    choice = choose_backends(config.validate())
    assert (choice.vlm, choice.video, choice.recon, choice.scenario) == ("sim", "sim", "sim", "kfc")
    data = config.to_dict()
    assert data["imagine"]["candidates"] == 3 and data["observation"]["folder"] == str(tmp_path / "obs")
    json.dumps(data)  # the effective config is JSON (run.json)


def test_flags_override_the_file(tmp_path):
    path = _write(tmp_path, '[run]\nout = "a"\n[observation]\nbag = "x.bag"\n[imagine]\ncandidates = 3\n')
    config = load_run_config(path).with_overrides(
        out=tmp_path / "b",
        **{"observation.folder": tmp_path / "obs", "imagine.candidates": 5, "imagine.sim.scenario": "kfc",
           "observation.instruction": None},
    )  # fmt: skip
    assert config.out == tmp_path / "b" and config.imagine.config.candidates == 5
    assert config.observation.folder == tmp_path / "obs" and config.observation.bag is None  # one source
    assert config.imagine.section("sim") == {"scenario": "kfc"}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[nope]\nx = 1\n", r"unknown table \[nope\]"),
        ("[run]\noutdir = 'x'\n", r"run.toml: run.outdir: unknown key"),
        ("[imagine.vlm]\napi_key = 'sk-x'\n", r"keys come only from the environment"),
        ("[feedback]\nmax_rmse_m = 'big'\n", r"feedback.max_rmse_m: must be a number"),
        ("[observation.extract]\nspeed = 1\n", r"observation.extract.speed: unknown key"),
        ("[run\n", "invalid TOML"),
    ],
)
def test_a_bad_config_file_names_the_file_and_the_key(tmp_path, text, message):
    with pytest.raises((ConfigError, InputFileError), match=message):
        load_run_config(_write(tmp_path, text))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"out": "none"}, "needs an output folder"),
        ({}, "exactly one source"),
        ({"observation.frames": "f"}, "needs measured"),
        ({"observation.folder": "o", "observation.measured": "m.ply"}, "applies to a frames source only"),
        ({"observation.folder": "o", "feedback.max_rmse_m": -1.0}, "feedback.max_rmse_m: must be > 0"),
    ],
)
def test_inconsistent_settings_are_refused(tmp_path, changes, message):
    base = RunConfig() if changes.pop("out", None) else RunConfig(out=tmp_path / "run")
    config = base.with_overrides(**changes)
    with pytest.raises(ConfigError, match=message):
        config.validate()


@pytest.mark.parametrize(
    ("sections", "recon", "message"),
    [
        ({"vlm": {"backend": "sim"}, "video": {"backend": "dashscope"}}, "da3", "needs the sim video"),
        ({"video": {"backend": "sim"}}, "da3", r"imagine.sim.scenario: the sim backends need a scenario"),
        ({"video": {"backend": "dashscope"}}, "sim", "sim reconstruction re-creates simulated candidates"),
        ({"video": {"backend": "magic"}}, "da3", "unknown video backend 'magic'; choose one of: dashscope"),
    ],
)
def test_incoherent_backends_are_refused_before_anything_runs(tmp_path, sections, recon, message):
    from tadreamer.imagine.config import ConfigFile

    config = RunConfig(out=tmp_path, imagine=ConfigFile(None, sections=sections)).with_overrides(
        **{"reconstruct.backend": recon}
    )
    with pytest.raises(ConfigError, match=message):
        choose_backends(config)


# --------------------------------------------------------------------------- grounding rules


def _route(modes, span=4.0):
    n = len(modes)
    positions = np.column_stack([np.linspace(0, span, n), np.zeros(n), np.full(n, 0.25)])
    return Waypoints.from_arrays(Frame.START, np.linspace(0, 5, n), positions, modes=modes)


def _w(code, message, axis=None):
    return CalibrationWarning(WarningCode(code), message, axis)


def test_a_warning_that_voids_the_result_rejects_the_video():
    ground = [Mode.GROUND] * 4
    overlap, kappa = _w("low-overlap", "only 10% …"), _w("kappa-fallback", "…")
    verdict = assess([overlap, kappa], 0.05, _route(ground), max_rmse_m=0.5, axis_extent_m=0.5)
    assert not verdict.usable and verdict.reasons == ("low-overlap: only 10% …",)
    assert verdict.notes == ("kappa-fallback: …",)
    assert assess([kappa], 0.05, _route(ground), max_rmse_m=0.5, axis_extent_m=0.5).usable


def test_an_unobservable_axis_rejects_only_when_the_route_depends_on_it():
    z = _w("unobservable-axis", "the pairs fix the z scale only together with the translation", "z")
    y = _w("unobservable-axis", "the matched imagined points spread only 0.1 m along y", "y")
    kw = {"max_rmse_m": 0.5, "axis_extent_m": 0.5}
    assert assess([z], 0.05, _route([Mode.GROUND] * 4), **kw).usable  # rolling: terrain gives z
    flying = assess([z], 0.05, _route([Mode.GROUND, Mode.AIR, Mode.AIR, Mode.GROUND]), **kw)
    # a doubt, not a reason: another candidate may observe the axis; the last one is taken with it
    assert not flying.usable and flying.doubtful and not flying.reasons
    assert "the route flies" in flying.doubts[0]
    assert assess([y], 0.05, _route([Mode.GROUND] * 4), **kw).usable  # a straight route: no lateral span


def test_the_axis_is_read_from_the_warning_record_not_its_wording():
    # the message names y, the record says z: the record decides (a reworded message changes nothing)
    flying = _route([Mode.GROUND, Mode.AIR, Mode.AIR, Mode.GROUND])
    kw = {"max_rmse_m": 0.5, "axis_extent_m": 0.5}
    says_y_is_z = _w("unobservable-axis", "the y scale is poorly determined", "z")
    says_z_is_y = _w("unobservable-axis", "the z scale is poorly determined", "y")
    assert assess([says_y_is_z], 0.05, flying, **kw).doubtful
    assert assess([says_z_is_y], 0.05, flying, **kw).usable


def test_calibration_names_the_axis_of_an_unobservable_warning():
    from tadreamer.calibration.correspondences import PairSet
    from tadreamer.calibration.observability import pair_information, weak_scale_axes
    from tadreamer.scaled_transform import ScaledTransform

    rng = np.random.default_rng(0)
    n = 2000
    ground = np.column_stack([rng.uniform(0.5, 4, n), rng.uniform(-2, 2, n), rng.normal(-0.25, 0.01, n)])
    pairs = PairSet(ground, ground, np.full(n, 1 / n), np.zeros(n), n, 0, np.zeros(0))
    _, warnings = weak_scale_axes(pair_information(pairs, ScaledTransform.identity(), 1.5), 0.015)
    assert [(w.code, w.axis) for w in warnings] == [(WarningCode.UNOBSERVABLE_AXIS, "z")]
    assert CalibrationWarning.from_dict(warnings[0].to_dict()) == warnings[0]
    from tadreamer.calibration.problem import axis_spread_warning

    _, spread = axis_spread_warning(ground, 0.05, about_origin=False)
    assert [(w.code, w.axis) for w in spread] == [(WarningCode.UNOBSERVABLE_AXIS, "z")]


def test_a_high_or_missing_residual_rejects_the_video():
    route = _route([Mode.GROUND] * 3)
    high = assess([], 0.9, route, max_rmse_m=0.5, axis_extent_m=0.5)
    assert not high.usable and high.reasons[0].startswith("high-residual: trimmed RMSE 0.900 m")
    assert not assess([], math.nan, route, max_rmse_m=0.5, axis_extent_m=0.5).usable


# --------------------------------------------------------------------------- observation from files


def test_an_observation_from_images_and_a_start_cloud(tmp_path):
    from tadreamer.pipeline.config import ObservationSettings
    from tadreamer.pipeline.observation import build_observation

    frames = tmp_path / "images"
    frames.mkdir()
    for i in range(3):
        Image.fromarray(np.full((12, 16, 3), 40 * i, dtype=np.uint8)).save(frames / f"{i:03d}.png")
    cloud = tmp_path / "cloud.ply"
    pts = np.random.default_rng(0).uniform(-1, 1, (50, 3)) + np.array([3.0, 0.0, 0.0])
    write_cloud(cloud, PointCloud(pts, frame=Frame.START))
    world = tmp_path / "world.json"
    world.write_text(
        json.dumps({"T_world_start": {"translation": [1, 2, 0], "quaternion_xyzw": [0, 0, 0, 1]}})
    )
    settings = ObservationSettings(
        frames=frames, measured=cloud, hfov_deg=90.0, world=world, frame_interval_s=0.5, instruction="x"
    )
    obs = build_observation(settings, tmp_path / "run" / "observation")
    assert len(obs) == 3 and np.allclose(obs.times, [0.0, 0.5, 1.0])
    assert obs.intrinsics is not None and math.isclose(obs.intrinsics.hfov, math.radians(90.0))
    np.testing.assert_allclose(obs.measured_in_start().points, pts, atol=1e-12)  # start needs no extrinsics
    assert obs.extrinsics_source == "none-needed" and obs.world_source == "given"
    np.testing.assert_allclose(obs.T_world_start[:3, 3], [1, 2, 0])
    assert (frames / "000.png").is_file()  # the user's files are only read


def test_an_observation_from_images_without_any_refuses_clearly(tmp_path):
    from tadreamer.pipeline.config import ObservationSettings
    from tadreamer.pipeline.observation import build_observation

    (tmp_path / "empty").mkdir()
    settings = ObservationSettings(frames=tmp_path / "empty", measured=tmp_path / "c.ply")
    with pytest.raises(InputFileError, match=r"contains no image frames \(.png, .jpg, .jpeg, .webp\)"):
        build_observation(settings, tmp_path / "out")


# --------------------------------------------------------------------------- CLI


def test_run_without_a_source_is_one_line_and_writes_nothing(tmp_path):
    result = runner.invoke(app, ["run", "--out", str(tmp_path / "r"), "--quiet"])
    assert result.exit_code == 1 and "exactly one source" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "r").exists()


def test_run_refuses_a_non_empty_folder_without_resume(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / "mine.txt").write_text("mine")
    result = runner.invoke(
        app, ["run", "--out", str(out), "--observation", str(tmp_path), "--video-backend", "sim",
              "--scenario", "kfc", "--recon-backend", "sim", "--quiet"],
    )  # fmt: skip
    assert result.exit_code == 1 and "exists and is not empty; choose a new folder" in result.output
    assert (out / "mine.txt").read_text() == "mine" and sorted(p.name for p in out.iterdir()) == ["mine.txt"]


def test_demo_refuses_an_unknown_scenario(tmp_path):
    result = runner.invoke(app, ["demo", "--scenario", "atlantis", "--out", str(tmp_path / "d")])
    assert result.exit_code == 1 and "unknown scenario 'atlantis'" in result.output
    assert not (tmp_path / "d").exists()


def test_run_and_demo_are_in_the_help():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0 and "run" in result.output and "demo" in result.output


def test_progress_shows_stages_and_candidates_on_a_terminal_and_nothing_elsewhere(monkeypatch):
    import io

    from rich.console import Console

    import tadreamer.cli.run as cli_run
    from tadreamer.imagine.records import ImagineEvent
    from tadreamer.pipeline import PipelineEvent

    events = [
        PipelineEvent("start", "imagine"),
        PipelineEvent("imagine", "imagine", imagine=ImagineEvent("generating", 1, 2, "seed 7")),
        PipelineEvent("imagine", "imagine", imagine=ImagineEvent("judged", 1, 2, "valid")),
        PipelineEvent("done", "imagine", "selected round-1/candidate-2.mp4 (1.0 s)"),
        PipelineEvent("skip", "plan", "inputs unchanged; outputs reused"),
        PipelineEvent("decision", "calibrate", "rejected: low-overlap: only 10% …"),
    ]
    for terminal, expect in ((True, True), (False, False)):
        buffer = io.StringIO()
        console = Console(file=buffer, force_terminal=terminal, width=120, color_system=None)
        monkeypatch.setattr(cli_run, "err_console", console)
        with cli_run.Progress() as progress:
            for event in events:
                progress.event(event)
        text = buffer.getvalue()
        for needle in ("imagine: done selected round-1/candidate-2.mp4", "round 1 candidate 2: valid",
                       "plan: skipped (unchanged)", "decision: rejected: low-overlap"):  # fmt: skip
            assert (needle in text) is expect, (terminal, needle, text)
    buffer = io.StringIO()
    monkeypatch.setattr(cli_run, "err_console", Console(file=buffer, force_terminal=True))
    with cli_run.Progress(enabled=False) as progress:  # --quiet
        progress.event(events[0])
    assert buffer.getvalue() == ""
