"""The command-line rules (docs/cli.md) where they succeed: --force replaces, outputs are written
all or none, --drop-nonfinite drops and counts, --strict refuses a void calibration, angles that
look like radians warn, progress shows only on a terminal, SIGTERM leaves no temp files, and the
PX4/MAVLink exports of `tadreamer plan` read back."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

import tadreamer.cli.common as common
from tadreamer.cli import app
from tadreamer.frames import Frame
from tadreamer.io import write_cloud, write_waypoints
from tadreamer.io.atomic import staged_path, write_files_atomic
from tadreamer.types import PointCloud, Waypoints

runner = CliRunner()


@pytest.fixture
def ground(tmp_path: Path) -> Path:
    """A flat 8 × 8 m ground scan in 'world' (plus a copy with NaN rows) and three waypoints."""
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(0, 8, (600, 2)), np.zeros(600)])
    write_cloud(tmp_path / "map.ply", PointCloud(points, {}, Frame.WORLD))
    with_nan = points.copy()
    with_nan[:5] = np.nan
    np.savez(tmp_path / "map_nan.npz", points=with_nan, frame=np.array("world"))
    pos = [[1.0, 1.0, 0.2], [3.0, 2.0, 0.2], [5.0, 3.0, 1.5]]
    wps = Waypoints.from_arrays("world", [0, 2, 4], pos, modes=["ground", "ground", "air"])
    write_waypoints(tmp_path / "wps.json", wps)
    return tmp_path


def _plan(root: Path, *extra: str) -> object:
    return runner.invoke(app, ["plan", "--map", str(root / "map.ply"), "--waypoints", str(root / "wps.json"),
                               *extra])  # fmt: skip


def _hidden(root: Path) -> list[str]:
    return sorted(p.name for p in root.rglob(".*"))


def test_plan_writes_px4_and_mavlink_exports(ground: Path) -> None:
    mavutil = pytest.importorskip("pymavlink.mavutil")
    out = ground / "t.json"
    result = _plan(ground, "--out", str(out), "--px4-csv", str(ground / "px4.csv"),
                   "--mavlink", str(ground / "sp.tlog"), "--path-bag", str(ground / "p.bag"))  # fmt: skip
    assert result.exit_code == 0, result.output
    samples = json.loads(out.read_text())["samples"]
    rows = list(csv.DictReader(io.StringIO((ground / "px4.csv").read_text())))
    assert len(rows) == len(samples) and rows[0]["mode"] == "ground" and rows[-1]["mode"] == "air"
    x, y, z = samples[-1]["position"]  # ENU in the JSON, NED in the PX4 rows
    last = rows[-1]
    assert (float(last["x_m"]), float(last["y_m"]), float(last["z_m"])) == pytest.approx((y, x, -z), abs=1e-5)
    assert int(last["timestamp_us"]) == round(samples[-1]["t"] * 1e6)
    log = mavutil.mavlink_connection(str(ground / "sp.tlog"))
    messages = []
    while (msg := log.recv_match()) is not None:
        messages.append(msg)
    assert len(messages) == len(samples)
    assert {m.get_type() for m in messages} == {"SET_POSITION_TARGET_LOCAL_NED"}
    assert (messages[-1].x, messages[-1].y, messages[-1].z) == pytest.approx((y, x, -z), abs=1e-4)
    assert messages[-1]._timestamp == pytest.approx(samples[-1]["t"], abs=1e-6)
    raw = ground / "sp.mavlink"  # any other suffix: the bare packet stream
    assert _plan(ground, "--out", str(ground / "t2.json"), "--mavlink", str(raw)).exit_code == 0
    parser = mavutil.mavlink.MAVLink(None)
    assert len(parser.parse_buffer(raw.read_bytes()) or []) == len(samples)


def test_existing_outputs_need_force_and_are_then_replaced(ground: Path) -> None:
    outputs = {"--out": "t.json", "--csv": "t.csv", "--path-bag": "p.bag", "--px4-csv": "px4.csv"}
    args = [a for flag, name in outputs.items() for a in (flag, str(ground / name))]
    assert _plan(ground, *args).exit_code == 0
    for name in outputs.values():
        (ground / name).write_text("mine\n")
    refused = _plan(ground, *args)
    assert refused.exit_code == 1 and "exists; pass --force" in refused.stderr
    assert all((ground / name).read_text() == "mine\n" for name in outputs.values())
    replaced = _plan(ground, *args, "--force")
    assert replaced.exit_code == 0, replaced.output
    assert all((ground / name).read_text(errors="replace") != "mine\n" for name in outputs.values())
    from tadreamer.io import Bag

    with Bag(ground / "p.bag") as bag:
        assert "/tadreamer/path" in bag.topics or len(bag.topics) == 1
    assert _hidden(ground) == []
    # A rosbag2 folder is replaced whole.
    folder_bag = ["--out", str(ground / "r.json"), "--path-bag", str(ground / "r2")]
    assert _plan(ground, *folder_bag).exit_code == 0
    (ground / "r2" / "mine.txt").write_text("mine")
    assert _plan(ground, *folder_bag, "--force").exit_code == 0
    assert not (ground / "r2" / "mine.txt").exists() and (ground / "r2" / "metadata.yaml").is_file()
    assert _hidden(ground) == []


def test_plan_outputs_are_all_or_none_when_a_write_fails(
    ground: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import tadreamer.io.trajectory as trajectory_io

    def broken(path: object, traj: object) -> None:
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(trajectory_io, "write_trajectory_bag", broken)
    result = _plan(ground, "--out", str(ground / "t.json"), "--csv", str(ground / "t.csv"),
                   "--path-bag", str(ground / "p.bag"))  # fmt: skip
    assert result.exit_code == 1 and "Traceback" not in result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert errors == [f"error: {ground / 'p.bag'}: No space left on device"]  # the target, not a temp path
    assert sorted(p.name for p in ground.iterdir()) == ["map.ply", "map_nan.npz", "wps.json"]


def test_write_files_atomic_writes_all_or_none(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    with pytest.raises((NotADirectoryError, FileExistsError)):
        write_files_atomic({tmp_path / "a.json": "{}", tmp_path / "afile" / "b.md": "# b"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
    write_files_atomic({tmp_path / "a.json": "{}", tmp_path / "b.md": b"# b"})
    assert (tmp_path / "a.json").read_text() == "{}" and (tmp_path / "b.md").read_text() == "# b"


@pytest.mark.parametrize("old_kind", ["file", "folder", "none"])
def test_staged_path_replaces_a_file_or_folder_and_keeps_it_on_failure(tmp_path: Path, old_kind: str) -> None:
    target = tmp_path / "out"
    if old_kind == "file":
        target.write_text("old")
    elif old_kind == "folder":
        target.mkdir()
        (target / "old.txt").write_text("old")
    before = sorted(p.name for p in tmp_path.rglob("*"))

    def interrupted() -> None:
        with staged_path(target) as staged:
            staged.mkdir()
            raise KeyboardInterrupt  # Ctrl-C while writing: the old one stays, no temp folder is left

    with pytest.raises(KeyboardInterrupt):
        interrupted()
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
    with staged_path(target) as staged:
        staged.mkdir()
        (staged / "new.txt").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and (target / "new.txt").is_file()
    assert not (target / "old.txt").exists()


def test_drop_nonfinite_drops_and_counts(ground: Path) -> None:
    args = ["--map", str(ground / "map_nan.npz"), "--waypoints", str(ground / "wps.json")]
    refused = runner.invoke(app, ["plan", *args, "--out", str(ground / "t.json")])
    assert refused.exit_code == 1 and "5 of 600 points have NaN/inf" in refused.stderr
    done = runner.invoke(app, ["plan", *args, "--out", str(ground / "t.json"), "--drop-nonfinite"])
    assert done.exit_code == 0, done.output
    assert "dropped 5 of 600 points with NaN/inf coordinates" in done.stderr


def test_an_angle_that_looks_like_radians_warns(capsys: pytest.CaptureFixture[str]) -> None:
    assert common.degrees_option("--hfov", 70.0) == pytest.approx(np.radians(70.0))
    assert capsys.readouterr().err == ""
    assert common.degrees_option("--hfov", 1.21) == pytest.approx(np.radians(1.21))
    err = capsys.readouterr().err
    assert "--hfov 1.21" in err and "looks like radians" in err and "--hfov 69.33" in err


@pytest.mark.slow
def test_calibrate_strict_refuses_a_result_that_must_not_be_used(tmp_path: Path) -> None:
    rng = np.random.default_rng(15)
    box = rng.uniform([0.5, -2, -1], [6, 2, 2], (400, 3))
    write_cloud(tmp_path / "im.ply", PointCloud(box, {}, Frame.START))
    write_cloud(tmp_path / "me.ply", PointCloud(box + np.array([30.0, 0.0, 0.0]), {}, Frame.START))
    args = ["calibrate", "--imagined", str(tmp_path / "im.ply"), "--measured", str(tmp_path / "me.ply"),
            "--hfov", "70", "--out", str(tmp_path / "c.json")]  # fmt: skip
    strict = runner.invoke(app, [*args, "--strict"])
    assert strict.exit_code == 1 and "--strict: the calibration must not be used" in strict.stderr
    assert not (tmp_path / "c.json").exists()
    lenient = runner.invoke(app, args)
    assert lenient.exit_code == 0 and json.loads((tmp_path / "c.json").read_text())["warnings"]


def test_progress_only_on_a_terminal_and_never_with_quiet(monkeypatch: pytest.MonkeyPatch) -> None:
    for terminal, quiet, shown in [(True, False, True), (True, True, False), (False, False, False)]:
        buffer = io.StringIO()
        monkeypatch.setattr(common, "err_console", Console(file=buffer, force_terminal=terminal, width=100))
        with common.Steps("extracting frames", 3, quiet=quiet) as steps:
            for _ in range(3):
                steps.advance(1)
            steps.line("a line above the bar")
        with common.spinner("planning …", quiet=quiet):
            time.sleep(0.15)
        text = buffer.getvalue()
        assert ("a line above the bar" in text and "planning" in text) is shown, (terminal, quiet, text)
        assert bool(text) is shown


@pytest.mark.slow
def test_sigterm_leaves_no_temp_folder_and_exits_143(tmp_path: Path) -> None:
    out = tmp_path / "obs"
    command = [sys.executable, "-m", "tadreamer", "sim", "render", "kfc", "--out", str(out)]
    command += ["--frame-count", "60"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".obs.tmp-*")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert list(tmp_path.glob(".obs.tmp-*")), "the staged folder never appeared"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err.decode()
    assert b"Traceback" not in err and b"terminated" in err
    assert list(tmp_path.iterdir()) == [], os.listdir(tmp_path)
