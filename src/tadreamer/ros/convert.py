"""What the node publishes, as plain data (no ROS): Path poses, the modes list, status, markers.

The rospy layer (:mod:`tadreamer.ros.node`) only copies these into messages, so a ROS 2 adapter
is one more such layer. Everything here is in the map frame, stamped in integer nanoseconds of
the ROS clock (the sensor stamps, so a bag replay with ``/clock`` gives bag time).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tadreamer.frames import (
    M_START_CAM,
    FloatArray,
    make_transform,
    quaternion_from_rotation,
    rotation_from_yaw,
)
from tadreamer.types import Event, Mode, Trajectory, Waypoints

__all__ = [
    "T_CAMERA_BODY",
    "MarkerSpec",
    "PathPose",
    "marker_specs",
    "modes_json",
    "path_poses",
    "status_json",
]

#: ``T_camera_body``: the mission's body (FLU axes at the camera centre, the ``start``
#: convention) in the camera's optical frame (OpenCV axes); T_map_body = T_map_camera @ this.
T_CAMERA_BODY = np.linalg.inv(make_transform(M_START_CAM))


@dataclass(frozen=True)
class PathPose:
    """One pose of the Path: its stamp, position (m, map) and orientation (x, y, z, w; yaw only)."""

    stamp_ns: int
    position: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]


def path_poses(trajectory: Trajectory, start_ns: int) -> list[PathPose]:
    """The trajectory's samples as stamped poses: sample ``i`` at ``start_ns`` + its time from the
    trajectory's first sample (the robot's clock when the command starts)."""
    t = np.asarray(trajectory.t, dtype=np.float64)
    rel = np.rint((t - t[0]) * 1e9).astype(np.int64) if len(t) else np.zeros(0, np.int64)
    out = []
    for k in range(len(t)):
        q = quaternion_from_rotation(rotation_from_yaw(float(trajectory.yaw[k])))
        p = trajectory.position[k]
        out.append(
            PathPose(
                int(start_ns + rel[k]),
                (float(p[0]), float(p[1]), float(p[2])),
                (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            )
        )
    return out


def modes_json(trajectory: Trajectory) -> str:
    """``/tadreamer/modes``: a JSON list of "ground"/"air", one per pose of the Path."""
    return json.dumps([Mode(m).value for m in trajectory.modes])


def status_json(
    stage: str, iteration: int | None, warnings: list[str], errors: list[str], **extra: Any
) -> str:
    """``/tadreamer/status``: stage, iteration, warnings, errors (and any ``extra`` keys)."""
    doc: dict[str, Any] = {"stage": stage, "iteration": iteration, "warnings": warnings, "errors": errors}
    doc.update(extra)
    return json.dumps(_finite(doc))


@dataclass(frozen=True)
class MarkerSpec:
    """A visualization marker: ``ns``/``id`` name it, ``kind`` is "sphere" (a waypoint; ``scale``
    its bound's diameter when it has one), "cube" (take-off) or "cylinder" (landing); ``text`` a label."""

    ns: str
    id: int
    kind: str
    position: tuple[float, float, float]
    scale: float
    color: tuple[float, float, float, float]
    text: str


#: Colours (r, g, b, a) by marker.
GROUND_RGBA = (0.2, 0.7, 0.2, 0.8)
AIR_RGBA = (0.2, 0.4, 0.9, 0.8)
TAKEOFF_RGBA = (0.95, 0.6, 0.1, 0.9)
LAND_RGBA = (0.8, 0.2, 0.8, 0.9)
#: The sphere of a waypoint without a bound (m).
WAYPOINT_M = 0.15


def marker_specs(trajectory: Trajectory | None, route: Waypoints | None) -> list[MarkerSpec]:
    """Markers for the route's waypoints (a sphere, as wide as its bound, ``uncertainty_m``, when
    the waypoint has one) and the command's take-off and landing points."""
    out: list[MarkerSpec] = []
    if route is not None:
        for i, wp in enumerate(route):
            bound = wp.uncertainty_m
            ok = bound is not None and math.isfinite(bound) and bound > 0
            scale = 2.0 * bound if bound is not None and ok else WAYPOINT_M
            rgba = AIR_RGBA if wp.mode is Mode.AIR else GROUND_RGBA
            label = f"{i} {wp.mode.value}" + (f" ±{bound:.2f} m" if bound is not None and ok else "")
            out.append(MarkerSpec("waypoints", i, "sphere", _xyz(wp.position), scale, rgba, label))
    if trajectory is not None:
        k = 0
        for i, event in enumerate(trajectory.events):
            if event is None:
                continue
            takeoff = event is Event.TAKEOFF
            out.append(
                MarkerSpec(
                    "takeoff" if takeoff else "landing",
                    k,
                    "cube" if takeoff else "cylinder",
                    _xyz(trajectory.position[i]),
                    0.3,
                    TAKEOFF_RGBA if takeoff else LAND_RGBA,
                    event.value,
                )
            )
            k += 1
    return out


def _xyz(p: FloatArray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
