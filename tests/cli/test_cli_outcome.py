"""How a run's end reads on a terminal: a failed run in two lines, the effective config only when
asked for, the verdict of a simulated run."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from tadreamer.cli import app

runner = CliRunner()

LONG_REASON = (
    "no candidate video could be grounded and planned (3 tried; the last, round-1/candidate-4: segment 0 "
    "(ground, waypoints 8→9) is blocked: no traversable ground path from (7.33, 2.69) to (8.17, 1.84): "
    + "the edge of the scan (no ground measured beyond) (40 %); " * 12
    + ")"
)


@pytest.fixture
def failing_pipeline(monkeypatch, tmp_path):
    import tadreamer.pipeline
    from tadreamer.pipeline import PipelineError

    calls = {}

    def fail(config, **kwargs):
        calls.update(kwargs)
        root = Path(config.out)
        raise PipelineError(
            f"run {root} failed: {LONG_REASON}; report: {root / 'report.html'}",
            reason=LONG_REASON,
            root=root,
            report=root / "report.html",
        )

    monkeypatch.setattr(tadreamer.pipeline, "run_pipeline", fail)
    return calls


def test_a_failed_demo_prints_two_lines_and_no_config(failing_pipeline, tmp_path):
    args = ["demo", "--loop", "open", "--scenario", "notice", "--out", str(tmp_path / "d")]
    result = runner.invoke(app, args)
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 2, lines
    assert lines[0].startswith("error: run failed: no candidate video could be grounded and planned")
    assert len(lines[0]) <= 160 and "run.json" in lines[1] and "report.html" in lines[1]
    assert "effective config" not in result.output
    assert failing_pipeline["judge"] is not None  # a simulated observation is judged against its truth


def test_show_config_prints_the_effective_config(failing_pipeline, tmp_path):
    args = ["demo", "--loop", "open", "--scenario", "notice", "--out", str(tmp_path / "d"), "--show-config"]
    result = runner.invoke(app, args)
    assert result.exit_code == 1 and "effective config:" in result.output and '"imagine"' in result.output
