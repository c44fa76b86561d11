"""Figures a roboticist checks first: the planned trajectory on its map, and a calibration's fit.

Built on :class:`matplotlib.figure.Figure` directly (no pyplot, no global backend state), so they
work headless and in threads. Clouds are subsampled with a seeded generator before drawing:
scatter plots of millions of points say nothing more and take minutes.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from tadreamer.errors import InputFileError
from tadreamer.io.atomic import write_bytes_atomic
from tadreamer.types import Event, Mode, Trajectory, Waypoints

__all__ = [
    "FIGURE_SUFFIXES",
    "MODE_COLOURS",
    "UNOBSERVED_COLOUR",
    "calibration_figure",
    "draw_unobserved_band",
    "flag_runs",
    "save_figure",
    "trajectory_figure",
    "unobserved_handle",
]

FloatArray = NDArray[np.float64]

MODE_COLOURS = {Mode.GROUND: "#2ca02c", Mode.AIR: "#1f77b4"}
#: The band drawn under the parts of a path that lie in unobserved space (plots and 3D view).
UNOBSERVED_COLOUR = "#e377c2"
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
_EVENT_STYLE = {Event.TAKEOFF: ("^", "take-off"), Event.LAND: ("v", "landing")}
_MAX_DRAWN_POINTS = 40_000
_CORRIDOR_M = 1.0


def subsample(points: FloatArray, limit: int = _MAX_DRAWN_POINTS, seed: int = 0) -> FloatArray:
    """At most ``limit`` rows of ``points``, drawn without replacement by a seeded generator."""
    if len(points) <= limit:
        return points
    keep = np.random.default_rng(seed).choice(len(points), size=limit, replace=False)
    return points[np.sort(keep)]


def _mode_lines(x: FloatArray, y: FloatArray, modes: tuple[Mode, ...]) -> LineCollection:
    """Consecutive samples as segments, each coloured by the mode it starts in."""
    segments = np.stack([np.column_stack([x[:-1], y[:-1]]), np.column_stack([x[1:], y[1:]])], axis=1)
    colours = [MODE_COLOURS[m] for m in modes[:-1]]
    return LineCollection(segments, colors=colours, linewidths=2.0, zorder=3)


def flag_runs(flags: NDArray[np.bool_] | None) -> list[slice]:
    """The contiguous runs of True in ``flags`` (one per sample) as slices, each extended by one
    sample so that the run's last interval is drawn too (an interval is marked by its first
    sample, as the trajectory's ``unobserved_length_m`` counts it)."""
    if flags is None or not flags.any():
        return []
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(f.astype(np.int8)))
    return [slice(int(a), min(int(b) + 1, len(flags))) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def draw_unobserved_band(
    ax: Axes, x: FloatArray, y: FloatArray, unobserved: NDArray[np.bool_] | None
) -> None:
    """A wide translucent band under the path (``x``, ``y``, one value per sample) where
    ``unobserved`` (the trajectory file's per-sample flag) is set: drawn under the mode lines, so a
    part can be both imagined and unobserved. The same band in every figure that shows it."""
    for run in flag_runs(unobserved):
        ax.plot(x[run], y[run], color=UNOBSERVED_COLOUR, lw=8, alpha=0.35, solid_capstyle="butt", zorder=2)


def unobserved_handle() -> Line2D:
    """The legend entry of :func:`draw_unobserved_band`."""
    return Line2D([], [], color=UNOBSERVED_COLOUR, lw=8, alpha=0.35, label="in unobserved space")


def _arc_length(position: FloatArray) -> FloatArray:
    steps = np.linalg.norm(np.diff(position, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _legend_handles(has_events: set[Event]) -> list[Line2D]:
    handles = [Line2D([], [], color=c, lw=2, label=m.value) for m, c in MODE_COLOURS.items()]
    for event in (Event.TAKEOFF, Event.LAND):
        if event in has_events:
            marker, label = _EVENT_STYLE[event]
            handles.append(Line2D([], [], ls="", marker=marker, color="#d62728", label=label))
    return handles


def trajectory_figure(
    trajectory: Trajectory,
    map_points: FloatArray | None = None,
    waypoints: Waypoints | None = None,
    robot: Mapping[str, Any] | None = None,
    title: str | None = None,
    unobserved: NDArray[np.bool_] | None = None,
) -> Figure:
    """Top view on the map, height profile along the path, and speed over time, by mode.

    ``map_points`` (N, 3) and ``waypoints`` in the trajectory's frame (``world``); ``robot`` is
    the trajectory file's robot block (its per-mode ``max_speed`` lines are drawn when present);
    ``unobserved`` (one flag per sample, the file's ``unobserved``) is banded in the top view and
    the height profile as in the report.
    """
    p = trajectory.position
    s = _arc_length(p)
    events = {e for e in trajectory.events if e is not None}
    fig = Figure(figsize=(13, 4.6), layout="constrained")
    top, profile, speed = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.15, 1.3, 1.0]})

    if map_points is not None and len(map_points):
        drawn = subsample(np.asarray(map_points, dtype=np.float64))
        order = np.argsort(drawn[:, 2])  # higher points drawn last: obstacles stay visible
        sc = top.scatter(
            drawn[order, 0],
            drawn[order, 1],
            c=drawn[order, 2],
            s=0.6,
            cmap="Greys",
            alpha=0.6,
            linewidths=0,
            rasterized=True,
            zorder=1,
        )
        fig.colorbar(sc, ax=top, shrink=0.7, label="map height z (m)")
        near = _points_near_path(drawn, p)
        profile.scatter(
            s[near[1]],
            drawn[near[0], 2],
            s=1.5,
            c="0.55",
            linewidths=0,
            rasterized=True,
            label=f"map within {_CORRIDOR_M:.0f} m of the path",
        )
    draw_unobserved_band(top, p[:, 0], p[:, 1], unobserved)
    draw_unobserved_band(profile, s, p[:, 2], unobserved)
    top.add_collection(_mode_lines(p[:, 0], p[:, 1], trajectory.modes))
    profile.add_collection(_mode_lines(s, p[:, 2], trajectory.modes))
    for i, event in enumerate(trajectory.events):
        if event is not None:
            marker, _ = _EVENT_STYLE[event]
            top.plot(p[i, 0], p[i, 1], marker, color="#d62728", ms=8, zorder=4)
            profile.plot(s[i], p[i, 2], marker, color="#d62728", ms=8, zorder=4)
    top.plot(p[0, 0], p[0, 1], "o", color="k", ms=6, zorder=4)
    top.annotate("start", p[0, :2], textcoords="offset points", xytext=(5, 5))
    if waypoints is not None and len(waypoints):
        w = waypoints.positions
        top.scatter(
            w[:, 0], w[:, 1], s=28, facecolors="none", edgecolors="#ff7f0e", zorder=5, label="waypoints"
        )
        top.legend(loc="best", fontsize=8)
    top.set(xlabel="x (m)", ylabel="y (m)", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    top.autoscale_view()
    profile.set(xlabel="distance along the path (m)", ylabel="z (m)", title="height profile")
    profile.autoscale_view()
    handles = _legend_handles(events)
    if unobserved is not None and unobserved.any():
        handles.append(unobserved_handle())
    profile.legend(handles=handles, loc="best", fontsize=8)

    speeds = np.linalg.norm(trajectory.velocity, axis=1)
    speed.add_collection(_mode_lines(trajectory.t, speeds, trajectory.modes))
    for mode in (Mode.GROUND, Mode.AIR):
        limit = (robot or {}).get(mode.value, {}).get("max_speed")
        if limit is not None and mode in trajectory.modes:
            speed.axhline(
                float(limit), color=MODE_COLOURS[mode], ls="--", lw=0.8, label=f"{mode.value} limit"
            )
    speed.set(xlabel="t (s)", ylabel="speed (m/s)", title="speed")
    speed.autoscale_view()
    speed.set_ylim(bottom=0)
    if speed.get_legend_handles_labels()[0]:
        speed.legend(loc="best", fontsize=8)
    fig.suptitle(title or f"trajectory: {s[-1]:.1f} m, {trajectory.duration:.1f} s")
    return fig


def _points_near_path(points: FloatArray, path: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Indices of map points within the corridor (x-y distance) and of their nearest path sample."""
    dist, nearest = cKDTree(path[:, :2]).query(points[:, :2], distance_upper_bound=_CORRIDOR_M)
    inside = np.isfinite(dist)
    return np.flatnonzero(inside), nearest[inside]


def calibration_figure(
    imagined: FloatArray,
    measured: FloatArray,
    calibrated: FloatArray,
    summary: str = "",
) -> Figure:
    """Imagined vs measured cloud before and after calibration, top (x-y) and side (x-z) views.

    All three (N, 3) arrays in ``start``. The view is the measured cloud's extent with a margin:
    that is where the calibration is judged (the imagined cloud usually reaches much farther).
    """
    measured = subsample(np.asarray(measured, dtype=np.float64), seed=1)
    lo, hi = measured.min(axis=0), measured.max(axis=0)
    pad = 0.25 * np.maximum(hi - lo, 0.5)
    lo, hi = lo - pad, hi + pad
    fig = Figure(figsize=(11, 8))
    margins = {"left": 0.07, "right": 0.99, "top": 0.9, "bottom": 0.07, "hspace": 0.3, "wspace": 0.15}
    axes = fig.subplots(2, 2, gridspec_kw=margins)
    for row, (label, cloud) in enumerate(
        (("before (imagined as reconstructed)", imagined), ("after calibration", calibrated))
    ):
        cloud = np.asarray(cloud, dtype=np.float64)
        inside = np.all((cloud >= lo) & (cloud <= hi), axis=1)
        drawn = subsample(cloud[inside], seed=2)
        for col, (a, b) in enumerate(((0, 1), (0, 2))):
            ax = axes[row, col]
            # The measured cloud is the reference: drawn last, so it stays visible on top.
            ax.scatter(
                drawn[:, a],
                drawn[:, b],
                s=0.5,
                c="#d62728" if row == 0 else "#1f77b4",
                linewidths=0,
                alpha=0.5,
                rasterized=True,
                label="imagined",
            )
            ax.scatter(
                measured[:, a],
                measured[:, b],
                s=0.5,
                c="k",
                linewidths=0,
                alpha=0.6,
                rasterized=True,
                label="measured",
            )
            # the view box as data limits, widened to equal aspect: the axes fill their cell (no
            # white bands beside them)
            ax.update_datalim(np.array([[lo[a], lo[b]], [hi[a], hi[b]]]))
            ax.margins(0.0)
            ax.set_aspect("equal", adjustable="datalim")
            ax.autoscale_view()
            names = "xyz"
            ax.set(
                xlabel=f"{names[a]} (m, start frame)",
                ylabel=f"{names[b]} (m)",
                title=f"{label}: {'top' if col == 0 else 'side'} view",
            )
    handles = [
        Line2D([], [], ls="", marker="o", color=c, label=label)
        for c, label in (
            ("#d62728", "imagined, as reconstructed"), ("#1f77b4", "imagined, calibrated"), ("k", "measured")
        )
    ]  # fmt: skip
    fig.legend(handles=handles, loc="upper right", ncols=3, fontsize=9, frameon=False)  # off the data
    if summary:
        fig.suptitle(summary, x=0.02, ha="left")
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 130) -> Path:
    """Write ``fig`` atomically; the format follows the suffix (.png, .pdf, .svg)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in FIGURE_SUFFIXES:
        raise InputFileError(p, f"unsupported figure format '{p.suffix}' (use {', '.join(FIGURE_SUFFIXES)})")
    buffer = io.BytesIO()
    fig.savefig(buffer, format=suffix[1:], dpi=dpi)
    return write_bytes_atomic(p, buffer.getvalue())
