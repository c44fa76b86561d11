"""The whole run config is checked before anything is paid: a bad calibration method, option or
robot value is one line naming the file and the dotted key, with no candidate generated;
``run --check`` validates and prints without running a stage; a batch refuses a bad run before
its first run starts; backend options written in the TOML reach the backend."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tadreamer.cli import app
from tadreamer.errors import ConfigError
from tadreamer.pipeline import load_run_config
from tadreamer.pipeline.backends import Backends, choose_backends

from .conftest import tiny_observation

runner = CliRunner()

GOOD = """\
[run]
out = "run"
[observation]
folder = "obs"
[imagine]
candidates = 2
[imagine.vlm]
backend = "sim"
[imagine.video]
backend = "sim"
[imagine.sim]
scenario = "notice"
width = 48
height = 36
hfov_deg = 80.0
fps = 4.0
[reconstruct]
backend = "sim"
[calibrate]
method = "ours"
[plan.robot]
radius = 0.2
"""


@pytest.fixture(scope="module")
def observation(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real (tiny, simulated) observation: with a good config the run would go on to generate."""
    return tiny_observation(tmp_path_factory.mktemp("obs") / "obs")


@pytest.fixture
def generations(monkeypatch: pytest.MonkeyPatch) -> list[object]:
    """Every call of the sim video backend's ``generate`` (none may happen before validation)."""
    from tadreamer.backends.video.sim import SimVideoGenerator

    calls: list[object] = []
    original = SimVideoGenerator.generate

    async def counted(self, request, out, state):  # type: ignore[no-untyped-def]
        calls.append(request)
        return await original(self, request, out, state)

    monkeypatch.setattr(SimVideoGenerator, "generate", counted)
    return calls


def _config(folder: Path, observation: Path, text: str = GOOD) -> Path:
    path = folder / "run.toml"
    path.write_text(text.replace('folder = "obs"', f'folder = "{observation}"'), encoding="utf-8")
    return path


def _one_error_line(output: str) -> str:
    lines = [line for line in output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), output
    assert "Traceback" not in output
    return lines[0]


ICP = "[calibrate.options.icp]\n{}\n[calibrate]\n"
BAD = [
    ("a misspelt method", ('method = "ours"', 'method = "our"'), "calibrate.method",
     "unknown calibration method 'our'"),
    ("an unknown calibration option", ("[calibrate]\n", ICP.format("roundz = 2")),
     "calibrate.options.icp.roundz", "unknown key"),
    ("a calibration option out of range", ("[calibrate]\n", ICP.format("rounds = 0")),
     "calibrate.options.icp.rounds", "must be an integer >= 1"),
    ("a negative robot radius", ("radius = 0.2", "radius = -3"), "plan.robot.radius", "must be > 0"),
    ("an unknown backend option", ("[imagine.sim]\n", "[imagine.sim]\nzoom = 2\n"), "imagine.sim.zoom",
     "unknown key"),
]  # fmt: skip


@pytest.mark.parametrize(("change", "key", "problem"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_value_fails_before_any_candidate_is_generated(
    tmp_path, observation, generations, change, key, problem
):
    config = _config(tmp_path, observation, GOOD.replace(*change))
    result = runner.invoke(app, ["run", "--config", str(config), "--quiet"])
    assert result.exit_code == 1, result.output
    line = _one_error_line(result.output)
    assert f"{config}: {key}: " in line and problem in line, line
    assert generations == [] and not (tmp_path / "run").exists()  # no candidate, no run folder


@pytest.mark.parametrize(("change", "key", "problem"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_run_check_refuses_the_same_config(tmp_path, observation, generations, change, key, problem):
    config = _config(tmp_path, observation, GOOD.replace(*change))
    result = runner.invoke(app, ["run", "--check", "--config", str(config)])
    assert result.exit_code == 1, result.output
    assert f"{key}: " in _one_error_line(result.output)
    assert generations == [] and not (tmp_path / "run").exists()


def test_run_check_prints_the_resolved_config_and_runs_nothing(tmp_path, observation, generations):
    config = _config(tmp_path, observation)
    result = runner.invoke(app, ["run", "--check", "--config", str(config), "--candidates", "3"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["imagine"]["candidates"] == 3 and data["calibrate"]["method"] == "ours"
    assert data["out"] == str(tmp_path / "run") and data["plan"]["robot_table"] == {"radius": 0.2}
    assert data["backends"]["video"]["backend"] == "sim" and data["backends"]["sim"]["scenario"] == "notice"
    assert "config ok (simulated backends): no stage was run" in result.stderr
    assert generations == [] and not (tmp_path / "run").exists()


def test_feedback_alternatives_is_no_longer_a_key(tmp_path, observation):
    """It was parsed and never read: a key that does nothing is refused, not ignored."""
    config = _config(tmp_path, observation, GOOD + "[feedback]\nalternatives = false\n")
    with pytest.raises(ConfigError, match=r"feedback.alternatives: unknown key"):
        load_run_config(config)


def test_the_run_flags_are_the_schemas_settings():
    from tadreamer.pipeline.config import run_flags

    flags = {f.key: f.names[0] for f in run_flags()}
    assert flags["imagine.vlm.model"] == "--vlm-model" and flags["reconstruct.weights"] == "--weights"
    assert flags["feedback.enabled"] == "--no-feedback" and flags["out"] == "--out"
    result = runner.invoke(app, ["run", "--help"])
    for name in flags.values():
        assert name in result.output, name


# --------------------------------------------------------------------------- batch


def test_a_batch_refuses_a_bad_run_before_the_first_run_starts(tmp_path, generations):
    spec = tmp_path / "batch.toml"
    spec.write_text(
        "[defaults]\nsim = { width = 48, height = 36, fps = 4.0, tof_width = 64, tof_height = 48, "
        "frames = 2 }\n"
        '[[runs]]\nname = "good"\nscenario = "notice"\n'
        '[[runs]]\nname = "bad"\nscenario = "notice"\n'
        'overrides = { "calibrate.options" = { icp = { roundz = 2 } } }\n',
        encoding="utf-8",
    )
    out = tmp_path / "out"
    result = runner.invoke(app, ["batch", str(spec), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 1, result.output
    line = _one_error_line(result.output)
    assert "batch.toml: run bad: calibrate.options.icp.roundz: unknown key" in line, line
    assert generations == [] and not out.exists()  # not even the good run began


# --------------------------------------------------------------------------- backend options


def test_backend_options_from_the_toml_reach_the_backends(tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test")
    monkeypatch.setenv("DASHSCOPE_API_KEY", "sk-test")
    path = tmp_path / "run.toml"
    path.write_text(
        '[run]\nout = "r"\ncache = false\n[observation]\nfolder = "obs"\n'
        '[imagine.vlm]\nbackend = "openai"\n[imagine.vlm.options]\ntemperature = 0.25\nmax_retries = 5\n'
        '[imagine.video]\nbackend = "dashscope"\n[imagine.video.options]\nwatermark = true\ntimeout_s = 7\n'
        "[reconstruct.options]\nprocess_res = 336\n",
        encoding="utf-8",
    )
    config = load_run_config(path).validate()
    choice = choose_backends(config)
    parts = Backends(config, choice)
    assert (parts.vlm.temperature, parts.vlm.max_retries) == (0.25, 5)  # type: ignore[attr-defined]
    assert (parts.video.watermark, parts.video.timeout_s) == (True, 7.0)  # type: ignore[attr-defined]
    assert choice.recon_options.process_res == 336
    identity = choice.identity()  # hashed into the stage inputs: a changed option re-runs its stage
    assert identity["vlm"]["options"] == {"temperature": 0.25, "max_retries": 5}
    assert identity["reconstruct"] == {"options": {"process_res": 336}}


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("[imagine.video.options]\nsteps = 3\n", "imagine.video.options.steps: unknown key"),
        ("[imagine.vlm.options]\ntemperature = -1\n", "imagine.vlm.options.temperature: must be >= 0"),
        ("[reconstruct]\nbackend = \"navdreamer\"\n[reconstruct.options]\nhalf = true\n",
         "reconstruct.options.half: unknown key"),
        ("[imagine.video.options]\nprotocol = \"fast\"\n",
         "imagine.video.options.protocol: must be one of 'auto', 'media', 'legacy'"),
    ],
)  # fmt: skip
def test_bad_backend_options_name_the_file_and_the_key(tmp_path, monkeypatch, table, message):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test")
    path = tmp_path / "run.toml"
    path.write_text('[run]\nout = "r"\n[observation]\nfolder = "obs"\n' + table, encoding="utf-8")
    with pytest.raises(ConfigError, match=message) as info:
        load_run_config(path).validate()
    assert str(info.value).startswith(f"{path}: ")


def test_default_backend_identity_is_unchanged():
    """No option given: the identity (hashed into stage inputs) is as before, so runs resume."""
    from tadreamer.pipeline.config import RunConfig

    choice = choose_backends(RunConfig())
    assert set(choice.identity()) == {"vlm", "video", "sim"}
    assert "options" not in choice.identity()["vlm"] and "options" not in RunConfig().reconstruct.to_dict()
