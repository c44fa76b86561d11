"""Trajectory JSON (``tadreamer plan --out``) read back: ``{"robot", "samples", "metrics"}``.

Writing lives with the planner (:mod:`tadreamer.planning.export`); reading is here so that
plots, reports and exporters can work from the file alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.io.atomic import read_json
from tadreamer.types import Trajectory

__all__ = ["TrajectoryDocument", "read_trajectory", "trajectory_from_dict"]

_VECTORS = ("position", "velocity", "acceleration")


@dataclass(frozen=True, eq=False)
class TrajectoryDocument:
    """A trajectory file's content: the samples plus the robot parameters and metrics it records."""

    trajectory: Trajectory
    robot: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)


def trajectory_from_dict(data: Any) -> TrajectoryDocument:
    """Parse the trajectory contract; raises ValidationError naming the offending sample."""
    if not isinstance(data, dict):
        raise ValidationError("trajectory file must hold a JSON object with 'samples'")
    samples = data.get("samples")
    if not isinstance(samples, list) or not samples:
        raise ValidationError("trajectory file lacks a non-empty 'samples' list")
    columns: dict[str, list[Any]] = {k: [] for k in ("t", "yaw", "mode", "event", *_VECTORS)}
    for i, sample in enumerate(samples):
        if not isinstance(sample, dict):
            raise ValidationError(f"sample {i} is not an object")
        missing = [k for k in ("t", "position", "mode") if k not in sample]
        if missing:
            raise ValidationError(f"sample {i} lacks {', '.join(missing)}")
        for key in _VECTORS:
            value = sample.get(key, [0.0, 0.0, 0.0])
            if not isinstance(value, list) or len(value) != 3:
                raise ValidationError(f"sample {i}: '{key}' must be a list of 3 numbers")
            columns[key].append(value)
        columns["t"].append(sample["t"])
        columns["yaw"].append(sample.get("yaw", 0.0))
        columns["mode"].append(sample["mode"])
        columns["event"].append(sample.get("event"))
    try:
        trajectory = Trajectory(
            t=np.asarray(columns["t"], dtype=np.float64),
            position=np.asarray(columns["position"], dtype=np.float64),
            velocity=np.asarray(columns["velocity"], dtype=np.float64),
            acceleration=np.asarray(columns["acceleration"], dtype=np.float64),
            yaw=np.asarray(columns["yaw"], dtype=np.float64),
            modes=tuple(columns["mode"]),
            events=tuple(columns["event"]),
        )
    except (TypeError, ValueError) as exc:  # non-numeric entries, unknown mode/event names
        raise ValidationError(f"malformed samples: {exc}") from None
    robot = data.get("robot", {})
    metrics = data.get("metrics", {})
    return TrajectoryDocument(
        trajectory,
        dict(robot) if isinstance(robot, dict) else {},
        dict(metrics) if isinstance(metrics, dict) else {},
    )


def read_trajectory(path: str | Path) -> TrajectoryDocument:
    """Read a trajectory JSON; errors name the file and the problem."""
    p = Path(path)
    try:
        return trajectory_from_dict(read_json(p))
    except ValidationError as exc:
        raise InputFileError(p, str(exc)) from None
