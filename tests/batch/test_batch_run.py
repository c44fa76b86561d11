"""`tadreamer batch` in this process: every run in DIR/runs/NAME, a failing run recorded while the
batch goes on, the summary, and a killed batch that, started again, skips what finished."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tadreamer.batch.summary import STAGES

from .conftest import RUN_NAMES, comparable, invoke

pytestmark = pytest.mark.slow


def test_a_batch_runs_every_run_records_the_failure_and_goes_on(serial_batch):
    out, result = serial_batch.out, serial_batch.result
    assert result.exit_code == 1, result.output  # a run failed: the batch says so, after all of them
    assert "1 of 3 runs did not finish ok" in result.output and "Traceback" not in result.output
    data = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert data["finished"] and data["counts"] == {"failed": 1, "ok": 2}
    broken, *notice = data["records"]
    assert [r["name"] for r in data["records"]] == RUN_NAMES
    assert broken["status"] == "failed" and "frames.json" in broken["error"]
    for r in notice:  # the runs after the failed one ran, each in its own folder
        assert r["status"] == "ok" and r["simulated"] and not r["resumed"]
        assert (out / r["folder"] / "run.json").is_file() and (out / r["folder"] / "plan").is_dir()
        assert set(r["checks"]) == {"reached", "collision_free", "modes"}
        assert r["spend"]["generations"] == 2 and r["attempts"] == 1
    assert data["spend"]["generations"] == 4 and data["quota"]["granted"] == 4
    markdown = (out / "summary.md").read_text(encoding="utf-8")
    assert "| notice-seed0 (sim) | ok |" in markdown and "| broken | failed |" in markdown
    marker = json.loads((out / "batch.json").read_text(encoding="utf-8"))
    assert [i["runs"] for i in marker["invocations"]] == [RUN_NAMES]


def test_the_summary_fills_every_column_and_names_the_failed_checks(serial_batch):
    markdown = (serial_batch.out / "summary.md").read_text(encoding="utf-8")
    head, _, *rows = [line for line in markdown.splitlines() if line.startswith("|")]
    assert "wall (s)" in head and "total (s)" not in head
    for row in rows[1:]:  # the two finished runs: no empty cell (the report's seconds included)
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert all(cells), row
    data = json.loads((serial_batch.out / "summary.json").read_text(encoding="utf-8"))
    for r in data["records"][1:]:
        failed = [k for k, v in r["checks"].items() if not v]
        shown = "yes" if not failed else f"no (failed: {', '.join(failed)})"
        assert f"| {r['name']} (sim) | ok | {shown} |" in markdown
    assert "s wall for the batch" in markdown and markdown.count(" s wall") == 1  # one seconds figure


def test_a_finished_batch_run_again_skips_every_finished_run(serial_batch, tmp_path, monkeypatch):
    import shutil

    import tadreamer.batch.runs

    def no_render(*args, **kwargs):
        raise AssertionError("a finished, unchanged run renders no scene when resumed")

    monkeypatch.setattr(tadreamer.batch.runs, "render_scenario", no_render)
    out = tmp_path / "out"
    shutil.copytree(serial_batch.out, out)
    again = invoke("batch", str(serial_batch_spec(out)), "--out", str(out), "--workers", "1", "-q")
    assert again.exit_code == 1, again.output
    records = json.loads((out / "summary.json").read_text(encoding="utf-8"))["records"]
    for r in records[1:]:
        assert r["resumed"] and set(r["skipped"]) >= set(STAGES) - {"report"}, r
    assert json.loads((out / "summary.json").read_text(encoding="utf-8"))["quota"]["granted"] == 0
    assert comparable(out, ignore=RESUMED) == without(serial_batch.summary, RESUMED)


#: What a resumed batch reports differently: which runs resumed and skipped what, and what the
#: quota granted in this invocation (nothing to a run that only resumed).
RESUMED = frozenset({"resumed", "skipped", "quota"})


def without(summary: dict, keys: frozenset[str]) -> dict:
    records = [{k: v for k, v in r.items() if k not in keys} for r in summary["records"]]
    return {**{k: v for k, v in summary.items() if k not in keys}, "records": records}


def serial_batch_spec(out):
    return json.loads((out / "batch.json").read_text(encoding="utf-8"))["invocations"][0]["spec"]


def test_a_killed_batch_started_again_resumes(tiny_spec, serial_batch, tmp_path):
    """SIGKILL the batch once its first simulated run has finished; the second invocation skips
    that run's stages, finishes the rest, and ends with the summary of a batch run in one go."""
    out = tmp_path / "out"
    command = [sys.executable, "-m", "tadreamer", "batch", str(tiny_spec), "--out", str(out), "-q"]
    command += ["--workers", "1"]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                records = json.loads((out / "summary.json").read_text(encoding="utf-8"))["records"]
            except (OSError, ValueError, KeyError):
                records = []
            if any(r["name"] == "notice-seed0" and r["status"] == "ok" for r in records):
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the batch finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    first = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert not first["finished"] and first["records"][2]["status"] == "not run"
    again = invoke("batch", str(tiny_spec), "--out", str(out), "--workers", "1", "-q")
    assert again.exit_code == 1, again.output
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    seed0, seed1 = summary["records"][1:]
    assert seed0["resumed"] and set(seed0["skipped"]) >= {"observation", "imagine", "reconstruct", "plan"}
    assert seed1["status"] == "ok" and summary["finished"]
    assert comparable(out, ignore=RESUMED) == without(serial_batch.summary, RESUMED)
    marker = json.loads((out / "batch.json").read_text(encoding="utf-8"))
    assert len(marker["invocations"]) == 2
