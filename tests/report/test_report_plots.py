"""Figures: what they draw, how they are written, and the `tadreamer plot` commands."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgba
from typer.testing import CliRunner

from tadreamer.calibration import calibrate
from tadreamer.cli import app
from tadreamer.errors import InputFileError
from tadreamer.io import write_cloud, write_json_atomic, write_waypoints
from tadreamer.report.plots import (
    MODE_COLOURS,
    calibration_figure,
    save_figure,
    subsample,
    trajectory_figure,
)
from tadreamer.types import Mode, PointCloud, Trajectory, Waypoint, Waypoints

runner = CliRunner()
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _hop_trajectory() -> Trajectory:
    """10 m on the ground, a 2 m hop through the air, back on the ground."""
    t = np.linspace(0.0, 20.0, 201)
    x = t * 0.5
    air = (t >= 8.0) & (t < 12.0)
    z = np.where(air, 2.0 * np.sin(np.pi * (t - 8.0) / 4.0) + 0.2, 0.2)
    position = np.column_stack([x, np.zeros_like(x), z])
    velocity = np.gradient(position, t, axis=0)
    modes = tuple(Mode.AIR if a else Mode.GROUND for a in air)
    events = [None] * len(t)
    events[int(np.argmax(air))] = "takeoff"
    events[int(np.flatnonzero(air)[-1]) + 1] = "land"
    return Trajectory(t, position, velocity, np.zeros_like(position), np.zeros_like(t), modes, tuple(events))


def _floor(n: int = 5000) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.column_stack([rng.uniform(-1, 11, n), rng.uniform(-3, 3, n), rng.normal(0, 0.01, n)])


def test_trajectory_figure_colours_each_segment_by_its_mode_and_marks_events():
    traj = _hop_trajectory()
    fig = trajectory_figure(traj, _floor(), robot={"ground": {"max_speed": 1.0}, "air": {"max_speed": 2.0}})
    top, profile, speed = fig.axes[:3]
    lines = [c for c in top.collections if isinstance(c, LineCollection)]
    assert len(lines) == 1
    colours = lines[0].get_colors()
    expected = [to_rgba(MODE_COLOURS[m]) for m in traj.modes[:-1]]
    assert len(colours) == len(expected)
    assert np.allclose(colours, expected)
    markers = {line.get_marker() for line in profile.get_lines()}
    assert {"^", "v"} <= markers  # take-off and landing
    assert sorted(line.get_ydata()[0] for line in speed.get_lines()) == [1.0, 2.0]  # both limits
    # The profile shows the floor under the path (points within the corridor), not the whole map.
    assert 0 < len(profile.collections[0].get_offsets()) < 5000


def test_trajectory_figure_without_map_or_robot():
    fig = trajectory_figure(_hop_trajectory())
    assert len(fig.axes) == 3  # no colour bar without a map
    assert not fig.axes[2].get_lines()  # no speed limits without a robot block


def test_calibration_figure_views_the_measured_extent():
    rng = np.random.default_rng(1)
    measured = rng.uniform([1, -1, -0.3], [4, 1, 1.0], size=(2000, 3))
    imagined = np.concatenate([measured / 1.3, rng.uniform(0, 15, size=(500, 3))])  # reaches far
    fig = calibration_figure(imagined, measured, imagined * 1.3, "ours: test")
    assert len(fig.axes) == 4
    top_after = fig.axes[2]
    x0, x1 = top_after.get_xlim()
    assert x0 < 1.0 and 4.0 < x1 < 6.0  # measured 1–4 m plus a margin, not the imagined 15 m
    assert fig.get_suptitle() == "ours: test"


def test_subsample_is_seeded_and_bounded():
    points = np.arange(300.0).reshape(100, 3)
    assert subsample(points, 200) is points
    a, b = subsample(points, 10, seed=3), subsample(points, 10, seed=3)
    assert a.shape == (10, 3) and np.array_equal(a, b)


@pytest.mark.parametrize(("suffix", "magic"), [(".png", PNG_MAGIC), (".pdf", b"%PDF"), (".svg", b"<?xml")])
def test_save_figure_formats(tmp_path, suffix, magic):
    out = save_figure(trajectory_figure(_hop_trajectory()), tmp_path / f"t{suffix}")
    assert out.read_bytes().startswith(magic)
    assert [p.name for p in tmp_path.iterdir()] == [f"t{suffix}"]  # no temp files left


def test_save_figure_refuses_unknown_format(tmp_path):
    with pytest.raises(InputFileError, match=r"t\.jpeg: unsupported figure format"):
        save_figure(trajectory_figure(_hop_trajectory()), tmp_path / "t.jpeg")
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------- CLI


def _write_trajectory(path, traj: Trajectory) -> None:
    samples = [s.to_dict() for s in traj.samples()]
    write_json_atomic(path, {"robot": {"ground": {"max_speed": 1.0}}, "samples": samples, "metrics": {}})


def test_cli_plot_trajectory(tmp_path):
    traj = _hop_trajectory()
    _write_trajectory(tmp_path / "traj.json", traj)
    write_cloud(tmp_path / "map.ply", PointCloud(_floor(), frame="world"))
    write_waypoints(
        tmp_path / "wps.json",
        Waypoints(
            "world", (Waypoint(0, [0, 0, 0.2], 0.0, "ground"), Waypoint(20, [10, 0, 0.2], None, "ground"))
        ),
    )
    args = ["plot", "trajectory", str(tmp_path / "traj.json"), "--map", str(tmp_path / "map.ply")]
    result = runner.invoke(
        app, [*args, "--waypoints", str(tmp_path / "wps.json"), "--out", str(tmp_path / "t.png")]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "t.png").read_bytes().startswith(PNG_MAGIC)


def test_cli_plot_trajectory_bands_the_samples_in_unobserved_space_as_the_report_does(tmp_path, monkeypatch):
    import tadreamer.report.plots as plots
    from tadreamer.report.figures import trajectory_views_figure

    traj = _hop_trajectory()
    unobserved = np.array([m is Mode.AIR for m in traj.modes])
    samples = [dict(s.to_dict(), unobserved=bool(u)) for s, u in zip(traj.samples(), unobserved, strict=True)]
    write_json_atomic(tmp_path / "traj.json", {"robot": {}, "samples": samples, "metrics": {}})
    _write_trajectory(tmp_path / "old.json", traj)  # a file from before the flag: no band
    drawn = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, out: drawn.append(fig))
    for name in ("traj.json", "old.json"):
        result = runner.invoke(
            app, ["plot", "trajectory", str(tmp_path / name), "--out", str(tmp_path / "t.png")]
        )
        assert result.exit_code == 0, result.output

    def bands(ax):
        return [ln for ln in ax.get_lines() if ln.get_color() == plots.UNOBSERVED_COLOUR]

    top, profile = drawn[0].axes[:2]
    report = bands(trajectory_views_figure(traj, None, None, unobserved=unobserved).axes[0])[0]
    first = int(unobserved.argmax())
    run = slice(first, first + int(unobserved.sum()) + 1)  # the run and its last interval
    for ax in (top, profile):
        (band,) = bands(ax)
        assert (band.get_linewidth(), band.get_alpha()) == (report.get_linewidth(), report.get_alpha())
    assert np.array_equal(bands(top)[0].get_xydata(), traj.position[run, :2])
    assert np.array_equal(bands(profile)[0].get_ydata(), traj.position[run, 2])
    assert "in unobserved space" in [t.get_text() for t in profile.get_legend().get_texts()]
    assert not any(bands(ax) for ax in drawn[1].axes)
    assert "in unobserved space" not in [t.get_text() for t in drawn[1].axes[1].get_legend().get_texts()]


def test_cli_plot_trajectory_bad_file_is_one_line_and_writes_nothing(tmp_path):
    (tmp_path / "traj.json").write_text(
        json.dumps({"samples": [{"t": 0, "position": [0, 0], "mode": "ground"}]})
    )
    result = runner.invoke(
        app, ["plot", "trajectory", str(tmp_path / "traj.json"), "--out", str(tmp_path / "t.png")]
    )
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "traj.json: sample 0: 'position' must be a list of 3 numbers" in lines[0]
    assert not (tmp_path / "t.png").exists()


def test_cli_plot_refuses_to_overwrite_an_input(tmp_path):
    _write_trajectory(tmp_path / "traj.json", _hop_trajectory())
    before = (tmp_path / "traj.json").read_bytes()
    result = runner.invoke(
        app, ["plot", "trajectory", str(tmp_path / "traj.json"), "--out", str(tmp_path / "traj.json")]
    )
    assert result.exit_code == 1 and "also an input" in result.output
    assert (tmp_path / "traj.json").read_bytes() == before


def _plot_calibration(tmp_path, imagined: str, measured: str, out: str):
    args = ["plot", "calibration", str(tmp_path / "cal.json"), "--imagined", str(tmp_path / imagined)]
    return runner.invoke(app, [*args, "--measured", str(tmp_path / measured), "--out", str(tmp_path / out)])


@pytest.mark.slow
def test_cli_plot_calibration(tmp_path):
    rng = np.random.default_rng(2)
    measured = rng.uniform([1, -1, -0.3], [4, 1, 1.0], size=(800, 3))
    imagined = measured / np.array([1.2, 1.1, 0.9])
    cal = calibrate(PointCloud(imagined), PointCloud(measured), math.radians(70), method="raw")
    write_json_atomic(tmp_path / "cal.json", cal.to_dict())
    write_cloud(tmp_path / "im.ply", PointCloud(imagined))
    write_cloud(tmp_path / "me.ply", PointCloud(measured))
    result = _plot_calibration(tmp_path, "im.ply", "me.ply", "cal.svg")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "cal.svg").read_bytes().startswith(b"<?xml")


def test_cli_plot_calibration_names_a_broken_calibration_file(tmp_path):
    write_json_atomic(tmp_path / "cal.json", {"method": "ours"})
    write_cloud(tmp_path / "c.ply", PointCloud(np.random.default_rng(0).normal(size=(50, 3))))
    result = _plot_calibration(tmp_path, "c.ply", "c.ply", "cal.png")
    assert result.exit_code == 1
    assert "cal.json: calibration data lacks the key 'stage1'" in result.output
    assert not (tmp_path / "cal.png").exists()


def test_the_report_views_band_the_unobserved_part_and_dash_the_imagined_one_distinctly():
    from tadreamer.report.figures import UNOBSERVED_COLOUR, trajectory_views_figure

    traj = _hop_trajectory()
    air = np.array([m is Mode.AIR for m in traj.modes])
    unobserved = air.copy()
    imagined = np.zeros(len(air), dtype=bool)
    imagined[150:] = True
    fig = trajectory_views_figure(traj, None, None, imagined=imagined, unobserved=unobserved)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "in unobserved space" in labels and "over imagined geometry only" in labels
    for ax in fig.axes:
        bands = [ln for ln in ax.get_lines() if ln.get_color() == UNOBSERVED_COLOUR]
        dashes = [ln for ln in ax.get_lines() if ln.get_linestyle() not in ("-", "None")]
        assert len(bands) == 1 and bands[0].get_linewidth() > 4 and len(bands[0].get_xdata()) == air.sum() + 1
        assert len(dashes) == 1 and len(dashes[0].get_xdata()) == 51
    plain = trajectory_views_figure(traj, None, None)
    assert "in unobserved space" not in [t.get_text() for t in plain.legends[0].get_texts()]


def test_the_3d_view_carries_the_unobserved_band_only_where_there_is_one():
    from tadreamer.report.viewer import Layer, viewer_html

    path = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])
    banded = [False, True, True, False]
    html = viewer_html([Layer("path", path, kind="path", banded=banded, band_color="#e377c2")])
    data = json.loads(html.split("id='td3d-data'>", 1)[1].split("</script>", 1)[0])
    assert data["layers"][0]["band"] == banded and data["layers"][0]["bandColor"] == "#e377c2"
    none = viewer_html([Layer("path", path, kind="path", banded=[False] * 4)])
    assert '"band"' not in none
