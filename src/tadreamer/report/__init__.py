"""Reporting: figures (and, with the pipeline, the run report)."""

from tadreamer.report.plots import calibration_figure, save_figure, trajectory_figure

__all__ = ["calibration_figure", "save_figure", "trajectory_figure"]
