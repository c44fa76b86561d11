"""The mission section's figures: the measured map and the waypoint bounds per iteration, and every
replanned trajectory over the executed path (top and side views, coloured by mode).

Plain arrays in, :class:`matplotlib.figure.Figure` out (no pyplot state), so the section that
reads the files (:mod:`tadreamer.report.mission`) stays apart from the drawing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import NDArray

from tadreamer.report import views
from tadreamer.report.plots import MODE_COLOURS
from tadreamer.types import Mode

__all__ = ["Path3", "growth_figure", "mission_views_figure"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Path3:
    """A path to draw: (N, 3) positions in ``world`` and the mode of each sample."""

    position: FloatArray
    modes: tuple[Mode, ...]
    label: str = ""


def growth_figure(
    iterations: Sequence[int],
    map_points: Sequence[float],
    bound_max: Sequence[float],
    bound_goal: Sequence[float],
    cap: float | None = None,
) -> Figure:
    """Left: the measured map's size (points) after each iteration, with its bound ``cap``;
    right: the remaining route's largest and last waypoint bound (``uncertainty_m``, m, 95 %) per
    iteration; NaN where an iteration stated none (drawn as a gap)."""
    fig = Figure(figsize=(11, 3.4))
    left, right = fig.subplots(1, 2, gridspec_kw={"left": 0.08, "right": 0.98, "top": 0.88, "bottom": 0.3})
    k = np.asarray(iterations, dtype=float)
    left.plot(k, np.asarray(map_points, dtype=float), "o-", color="#555555", label="measured map")
    if cap is not None:
        left.axhline(cap, color="#b00020", ls=":", lw=1, label="its bound (max_map_points)")
    left.set(xlabel="iteration", ylabel="points", title="the measured map after each iteration")
    left.set_ylim(bottom=0)
    left.legend(loc="upper center", bbox_to_anchor=(0.5, -0.3), ncols=2, fontsize=8, frameon=False)
    right.plot(k, np.asarray(bound_max, dtype=float), "o-", color="#ff7f0e", label="largest bound ahead")
    right.plot(k, np.asarray(bound_goal, dtype=float), "s--", color="#9467bd", label="the goal's bound")
    right.set(
        xlabel="iteration", ylabel="uncertainty_m (m, 95 %)", title="waypoint bounds of the route ahead"
    )
    right.set_ylim(bottom=0)
    right.legend(loc="upper center", bbox_to_anchor=(0.5, -0.3), ncols=2, fontsize=8, frameon=False)
    for ax in (left, right):
        ax.set_xticks(k if len(k) <= 20 else ax.get_xticks())
        ax.grid(alpha=0.3)
    return fig


def _segments(p: FloatArray, a: int, b: int) -> list[FloatArray]:
    """Consecutive samples as (2, 2) segments in the (a, b) plane."""
    pairs = np.stack([np.column_stack([p[:-1, a], p[:-1, b]]), np.column_stack([p[1:, a], p[1:, b]])], axis=1)
    return list(pairs)


def mission_views_figure(
    plans: Sequence[Path3],
    executed: Path3 | None,
    truth: Path3 | None,
    map_points: FloatArray | None,
    goal: FloatArray | None = None,
    true_goal: FloatArray | None = None,
) -> Figure:
    """Top (x–y) and side (x–z) views in ``world``: the final measured map (grey), each replanned
    trajectory (thin, by mode, its iteration number at its start), the executed path (the robot's
    estimates, thick, by mode) and, in simulation, the true path (black dashed); the loop's goal
    (✕) and the true goal (★). The legend sits below the views, off the data."""
    fig = Figure(figsize=(12, 5.6))
    for ax, a, b, name in views.top_side_views(fig, bottom=0.22):
        views.draw_map(ax, map_points, a, b, grey="0.7")
        for plan in plans:
            p = plan.position
            if len(p) < 2:
                continue
            colours = [MODE_COLOURS[m] for m in plan.modes[:-1]]
            ax.add_collection(
                LineCollection(_segments(p, a, b), colors=colours, linewidths=1.0, alpha=0.55, zorder=2)
            )
            if plan.label:
                ax.annotate(
                    plan.label, (p[0, a], p[0, b]), xytext=(3, 3), textcoords="offset points", fontsize=7
                )
        if executed is not None and len(executed.position) >= 2:
            p = executed.position
            colours = [MODE_COLOURS[m] for m in executed.modes[:-1]]
            ax.add_collection(LineCollection(_segments(p, a, b), colors=colours, linewidths=3.0, zorder=3))
            views.mark_start_end(ax, p, a, b)
        if truth is not None and len(truth.position) >= 2:
            ax.plot(truth.position[:, a], truth.position[:, b], color="k", ls=(0, (3, 3)), lw=1.0, zorder=4)
        views.mark_goals(ax, goal, true_goal, a, b)
        views.finish_view(ax, a, b, name)
    handles = [Line2D([], [], color=c, lw=3, label=f"executed, {m.value}") for m, c in MODE_COLOURS.items()]
    handles += [
        Line2D([], [], color=c, lw=1, alpha=0.55, label=f"planned, {m.value}")
        for m, c in MODE_COLOURS.items()
    ]
    if truth is not None:
        handles.append(Line2D([], [], color="k", lw=1, ls=(0, (3, 3)), label="true path (simulation)"))
    handles += views.start_end_handles("end")
    handles += views.goal_handles(goal, true_goal, "the loop's goal")
    fig.legend(handles=handles, loc="lower center", ncols=min(5, len(handles)), fontsize=8, frameon=False)
    return fig
