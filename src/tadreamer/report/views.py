"""The top (x–y) and side (x–z) views in ``world`` that the run report and the mission report
draw their paths in: the two axes, the measured map under the paths, the start, end and goal
markers, the axis labels, and the legend entries of those markers. One drawing for both reports
(:mod:`tadreamer.report.figures`, :mod:`tadreamer.report.mission_figures`), so their views read
alike and a change to one is a change to both."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import NDArray

from tadreamer.report.plots import subsample

__all__ = [
    "GOAL_COLOUR",
    "TRUE_GOAL_COLOUR",
    "View",
    "draw_map",
    "finish_view",
    "goal_handles",
    "mark_goals",
    "mark_start_end",
    "start_end_handles",
    "top_side_views",
]

FloatArray = NDArray[np.float64]
#: One view: its axes, the coordinates it shows (0 x, 1 y, 2 z) and its title.
View = tuple[Axes, int, int, str]

#: The goal the robot aimed at (the calibrated one) and the simulator's true goal.
GOAL_COLOUR = "#ff7f0e"
TRUE_GOAL_COLOUR = "#9467bd"


def top_side_views(fig: Figure, *, bottom: float) -> list[View]:
    """The two views side by side, ``bottom`` of the figure left for the legend below them."""
    top, side = fig.subplots(1, 2, gridspec_kw={"left": 0.06, "right": 0.99, "top": 0.93, "bottom": bottom})
    return [(top, 0, 1, "top view (x–y)"), (side, 0, 2, "side view (x–z)")]


def draw_map(ax: Axes, map_points: FloatArray | None, a: int, b: int, *, grey: str) -> None:
    """The measured map in ``grey`` under everything (a seeded subsample of 30,000 points)."""
    if map_points is not None and len(map_points):
        drawn = subsample(np.asarray(map_points, dtype=np.float64), 30_000, seed=3)
        ax.scatter(drawn[:, a], drawn[:, b], s=0.5, c=grey, linewidths=0, rasterized=True, zorder=1)


def mark_start_end(ax: Axes, position: FloatArray, a: int, b: int) -> None:
    """A path's start (●) and end (■)."""
    ax.plot(position[0, a], position[0, b], "o", color="k", ms=6, zorder=5)
    ax.plot(position[-1, a], position[-1, b], "s", color="k", ms=7, zorder=5)


def mark_goals(ax: Axes, goal: FloatArray | None, true_goal: FloatArray | None, a: int, b: int) -> None:
    """The goal the robot aimed at (✕) and, in simulation, the true goal (★), over everything."""
    if goal is not None:
        ax.plot(goal[a], goal[b], "X", color=GOAL_COLOUR, mec="k", ms=12, zorder=6)
    if true_goal is not None:
        ax.plot(true_goal[a], true_goal[b], "*", color=TRUE_GOAL_COLOUR, mec="k", ms=16, zorder=6)


def finish_view(ax: Axes, a: int, b: int, title: str) -> None:
    """Axis labels and title, equal scales, the limits around what was drawn."""
    ax.set(xlabel=f"{'xyz'[a]} (m, world)", ylabel=f"{'xyz'[b]} (m)", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()


def start_end_handles(end_label: str) -> list[Line2D]:
    """The legend entries of :func:`mark_start_end`; ``end_label`` says whose end it is."""
    return [
        Line2D([], [], ls="", marker="o", color="k", label="start"),
        Line2D([], [], ls="", marker="s", color="k", label=end_label),
    ]


def goal_handles(goal: FloatArray | None, true_goal: FloatArray | None, goal_label: str) -> list[Line2D]:
    """The legend entries of :func:`mark_goals`, for the goals drawn."""
    handles = []
    if goal is not None:
        handles.append(Line2D([], [], ls="", marker="X", color=GOAL_COLOUR, mec="k", label=goal_label))
    if true_goal is not None:
        label = "true goal (simulation)"
        handles.append(Line2D([], [], ls="", marker="*", color=TRUE_GOAL_COLOUR, mec="k", ms=10, label=label))
    return handles
