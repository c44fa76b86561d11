"""The run report's own figures: candidate thumbnails, the selected video with its mode timeline,
depth-error maps, and the trajectory's top and side views by mode. Matplotlib ``Figure`` objects
(no pyplot state) and plain PIL images, encoded for embedding by :func:`png_data_uri`."""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle
from numpy.typing import NDArray

from tadreamer.report import views
from tadreamer.report.plots import (
    MODE_COLOURS,
    UNOBSERVED_COLOUR,
    draw_unobserved_band,
    flag_runs,
    unobserved_handle,
)
from tadreamer.types import Event, Mode, ModeTimeline, Trajectory, Waypoints

__all__ = [
    "UNOBSERVED_COLOUR",
    "depth_error_figure",
    "figure_data_uri",
    "png_data_uri",
    "thumbnail_strip",
    "timeline_figure",
    "trajectory_views_figure",
]

_EVENTS = {Event.TAKEOFF: ("^", "take-off"), Event.LAND: ("v", "landing")}


def png_data_uri(image: NDArray[np.uint8]) -> str:
    """``data:image/png;base64,…`` of an (H, W, 3) or (H, W) uint8 image."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buffer, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def figure_data_uri(fig: Figure, dpi: int = 90) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def thumbnail_strip(frames: Sequence[NDArray[np.uint8]], height: int = 72) -> NDArray[np.uint8]:
    """The frames side by side, each scaled to ``height`` px (a candidate's first, middle, last)."""
    from PIL import Image

    tiles = []
    for frame in frames:
        img = Image.fromarray(np.asarray(frame, dtype=np.uint8))
        width = max(1, round(img.width * height / max(img.height, 1)))
        tiles.append(np.asarray(img.resize((width, height), Image.Resampling.BILINEAR)))
    gap = np.full((height, 2, 3), 255, dtype=np.uint8)
    parts: list[NDArray[np.uint8]] = []
    for k, tile in enumerate(tiles):
        if k:
            parts.append(gap)
        parts.append(tile)
    return np.hstack(parts)


def timeline_figure(frames: NDArray[np.uint8], times: NDArray[np.float64], timeline: ModeTimeline) -> Figure:
    """The selected video's sampled frames in a row, over its mode timeline (ground/air, take-off
    and landing times marked). The legend sits above the bar, off the data; labels near the end of
    the clip are written leftwards so they stay inside the axis."""
    k = len(frames)
    fig = Figure(figsize=(max(6.0, 1.6 * k), 3.1))
    grid = fig.add_gridspec(
        2, k, height_ratios=[3, 1], left=0.02, right=0.98, top=0.9, bottom=0.2, hspace=0.7
    )
    for i in range(k):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(frames[i])
        ax.set_axis_off()
        mode = timeline.mode_at(float(times[i]))
        ax.set_title(f"t={times[i]:.1f} s · {mode.value}", fontsize=8, color=MODE_COLOURS[mode])
    bar = fig.add_subplot(grid[1, :])
    edges = [0.0]
    for take, land in timeline.segments:
        edges += [take, timeline.duration_s if land is None else land]
    edges.append(timeline.duration_s)
    for a, b, mode in zip(edges[:-1], edges[1:], [Mode.GROUND, Mode.AIR] * len(edges), strict=False):
        if b > a:
            bar.axvspan(a, b, color=MODE_COLOURS[mode], alpha=0.75)
    end = timeline.duration_s

    def mark(t: float, text: str) -> None:
        right = t > 0.8 * end  # near the end: write leftwards, inside the axis
        bar.annotate(
            text, (t, 0.5), xytext=(-3 if right else 3, 0), textcoords="offset points", fontsize=8,
            ha="right" if right else "left", va="center", color="k",
        )  # fmt: skip

    for take, land in timeline.segments:
        bar.axvline(take, color="#d62728", lw=1.5)
        mark(take, "take-off")
        if land is not None:
            bar.axvline(land, color="#d62728", lw=1.5, ls="--")
            mark(land, "landed")
    bar.set(xlim=(0, end), ylim=(0, 1), yticks=[], xlabel="video time (s)")
    bar.legend(
        handles=[Line2D([], [], color=c, lw=6, label=m.value) for m, c in MODE_COLOURS.items()],
        loc="lower right",
        bbox_to_anchor=(1.0, 1.02),
        fontsize=8,
        ncols=2,
        frameon=False,
        borderaxespad=0.0,
    )
    return fig


#: Holes this many pixels or fewer from a value are filled from the nearest value, for display only:
#: a cloud rendered into the ToF camera leaves a dot grid where its points are sparser than pixels.
FILL_PX = 2.0


def _masked(image: NDArray[np.floating], valid: NDArray[np.bool_]) -> np.ma.MaskedArray:
    """``image`` as a masked image: holes within :data:`FILL_PX` of a value take the nearest one,
    the rest are masked (drawn grey)."""
    from scipy import ndimage

    values = np.asarray(image, dtype=np.float64)
    if not valid.any():
        return np.ma.masked_array(values, mask=np.ones_like(valid))
    distance, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
    filled = values[ri, ci]
    return np.ma.masked_array(filled, mask=distance > FILL_PX)


def depth_error_figure(
    reference: NDArray[np.float32],
    before: NDArray[np.float32],
    after: NDArray[np.float32],
    titles: tuple[str, str],
) -> Figure:
    """ToF depth, the imagined cloud's depth before and after calibration, and the absolute error
    maps on the common valid pixels (the pixels MADE and MARDE average over). Masked images: holes
    up to :data:`FILL_PX` pixels wide show the nearest value, pixels farther from any are grey."""
    from matplotlib import colormaps

    fig = Figure(figsize=(11, 5.4))
    axes = fig.subplots(2, 3, gridspec_kw={"left": 0.01, "right": 0.9, "top": 0.93, "bottom": 0.02})
    valid_ref = reference > 0
    top = float(np.percentile(reference[valid_ref], 98)) if valid_ref.any() else 1.0
    common = [valid_ref & (d > 0) for d in (before, after)]
    errors = [np.abs(np.asarray(d, dtype=np.float64) - reference) for d in (before, after)]
    finite = np.concatenate([e[c] for e, c in zip(errors, common, strict=True)])
    err_top = float(np.percentile(finite, 98)) if finite.size else 1.0
    depth_map = colormaps["viridis"].with_extremes(bad="0.85")
    error_map = colormaps["magma"].with_extremes(bad="0.85")
    for ax, image, title in zip(
        axes[0],
        (reference, before, after),
        ("ToF depth (measured)", "imagined, before", "imagined, after"),
        strict=True,
    ):
        shown = ax.imshow(
            _masked(image, image > 0), cmap=depth_map, vmin=0, vmax=top, interpolation="nearest"
        )
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    fig.colorbar(shown, cax=fig.add_axes((0.92, 0.55, 0.015, 0.36)), label="depth (m)")
    axes[1, 0].set_axis_off()
    axes[1, 0].text(
        0.02, 0.5, "absolute depth error\non the common valid pixels\n(grey: no value; holes up to\n"
        f"{FILL_PX:g} px filled for display)", fontsize=10,
        va="center",
    )  # fmt: skip
    for ax, error, valid, title in zip(axes[1, 1:], errors, common, titles, strict=True):
        shown = ax.imshow(
            _masked(error, valid), cmap=error_map, vmin=0, vmax=err_top, interpolation="nearest"
        )
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    fig.colorbar(shown, cax=fig.add_axes((0.92, 0.06, 0.015, 0.36)), label="|error| (m)")
    return fig


def _mode_lines(x: NDArray[np.float64], y: NDArray[np.float64], modes: tuple[Mode, ...]) -> LineCollection:
    segments = np.stack([np.column_stack([x[:-1], y[:-1]]), np.column_stack([x[1:], y[1:]])], axis=1)
    return LineCollection(segments, colors=[MODE_COLOURS[m] for m in modes[:-1]], linewidths=2.2, zorder=3)


def trajectory_views_figure(
    trajectory: Trajectory,
    map_points: NDArray[np.float64] | None,
    waypoints: Waypoints | None,
    *,
    imagined: NDArray[np.bool_] | None = None,
    goal: NDArray[np.float64] | None = None,
    true_goal: NDArray[np.float64] | None = None,
    bounds: NDArray[np.float64] | None = None,
    unobserved: NDArray[np.bool_] | None = None,
) -> Figure:
    """Top (x–y) and side (x–z) views of the trajectory (``world``), coloured by mode, take-offs
    and landings marked, over the measured map and the calibrated waypoints. ``imagined`` (N,)
    marks samples over geometry known only from the imagination (drawn dashed and lighter);
    ``goal`` is the calibrated goal (the last waypoint), ``true_goal`` the simulator's; ``bounds``
    (M,) m, each waypoint's uncertainty (``uncertainty_m``), drawn as a circle about it;
    ``unobserved`` (N,) marks samples in unobserved space (the trajectory file's per-sample flag),
    drawn as a wide translucent band under the path, so a part can be both. The legend sits below
    the views, off the data."""
    p = trajectory.position
    fig = Figure(figsize=(12, 5.4))
    for ax, a, b, name in views.top_side_views(fig, bottom=0.24):
        views.draw_map(ax, map_points, a, b, grey="0.6")
        draw_unobserved_band(ax, p[:, a], p[:, b], unobserved)
        ax.add_collection(_mode_lines(p[:, a], p[:, b], trajectory.modes))
        for run in flag_runs(imagined):  # over imagined geometry only: a dashed line along the path
            ax.plot(p[run, a], p[run, b], color="k", ls=(0, (3, 3)), lw=1.2, zorder=4)
        if waypoints is not None and len(waypoints):
            w = waypoints.positions
            ax.scatter(w[:, a], w[:, b], s=26, facecolors="none", edgecolors="#ff7f0e", zorder=4)
            if bounds is not None and len(bounds) == len(w):
                for centre, radius in zip(w, bounds, strict=True):
                    if np.isfinite(radius) and radius > 0:
                        ring = Circle((centre[a], centre[b]), float(radius), fill=False, ls=":", lw=1)
                        ring.set_edgecolor("#ff7f0e")
                        ax.add_patch(ring)
        for i, event in enumerate(trajectory.events):
            if event is not None:
                marker, _ = _EVENTS[event]
                ax.plot(p[i, a], p[i, b], marker, color="#d62728", ms=9, zorder=5)
        views.mark_start_end(ax, p, a, b)
        views.mark_goals(ax, goal, true_goal, a, b)
        views.finish_view(ax, a, b, name)
    handles = [Line2D([], [], color=c, lw=2, label=m.value) for m, c in MODE_COLOURS.items()]
    if imagined is not None and imagined.any():
        handles.append(Line2D([], [], color="k", lw=1.2, ls=(0, (3, 3)), label="over imagined geometry only"))
    if unobserved is not None and unobserved.any():
        handles.append(unobserved_handle())
    handles += [
        Line2D([], [], ls="", marker=m, color="#d62728", label=label) for m, label in _EVENTS.values()
    ]
    handles += views.start_end_handles("planned end")
    handles.append(Line2D([], [], ls="", marker="o", mfc="none", mec="#ff7f0e", label="calibrated waypoints"))
    if bounds is not None and waypoints is not None and len(bounds) == len(waypoints):
        handles.append(Line2D([], [], color="#ff7f0e", ls=":", lw=1, label="waypoint bound (uncertainty)"))
    handles += views.goal_handles(goal, true_goal, "calibrated goal")
    fig.legend(handles=handles, loc="lower center", ncols=min(6, len(handles)), fontsize=8, frameon=False)
    return fig
