"""``odometry.json``: the robot's odometry over an observation, one writer and one reader.

Written by ``tadreamer extract`` (from the bag's odometry topic) and by the simulator alike:
``source`` ("bag" or "sim"), the ``topic`` it came from (null for the simulator), ``frame_id``
(the odometry's world) and ``child_frame_id`` (the body), the pose ``convention``, the
``time_origin_ns`` the samples' ``t`` count from, and ``samples`` [{stamp_ns, t, position [3] m,
orientation_xyzw [4], linear_velocity [3] m/s | null, angular_velocity [3] rad/s | null}]
(velocities in the child frame; null where the source gives none).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tadreamer.errors import InputFileError
from tadreamer.io.atomic import read_json, write_json_atomic

__all__ = ["ODOMETRY_FILE", "OdometryLog", "read_odometry", "write_odometry"]

ODOMETRY_FILE = "odometry.json"
_CONVENTION = (
    "pose = T_frame_child (position m, orientation quaternion x y z w); twist in child_frame_id (m/s, rad/s)"
)


def _array(value: ArrayLike, width: int, dtype: type = np.float64) -> NDArray[Any]:
    arr: NDArray[Any] = np.asarray(value, dtype=dtype)
    if width:
        arr = arr.reshape(-1, width)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class OdometryLog:
    """Odometry samples as arrays: ``stamp_ns`` (N,), ``t`` (N,) s from ``time_origin_ns``,
    ``positions`` (N, 3) m and ``orientations_xyzw`` (N, 4) of ``child_frame_id`` in
    ``frame_id``; velocities (N, 3) in the child frame, or None when the source has none."""

    source: str
    frame_id: str
    child_frame_id: str
    time_origin_ns: int
    stamp_ns: NDArray[np.int64]
    positions: NDArray[np.float64]
    orientations_xyzw: NDArray[np.float64]
    linear_velocities: NDArray[np.float64] | None = None
    angular_velocities: NDArray[np.float64] | None = None
    topic: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "stamp_ns", _array(self.stamp_ns, 0, np.int64).reshape(-1))
        object.__setattr__(self, "positions", _array(self.positions, 3))
        object.__setattr__(self, "orientations_xyzw", _array(self.orientations_xyzw, 4))
        for name in ("linear_velocities", "angular_velocities"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _array(getattr(self, name), 3))

    @property
    def t(self) -> NDArray[np.float64]:
        return (self.stamp_ns - self.time_origin_ns) / 1e9

    def to_dict(self) -> dict[str, Any]:
        def row(i: int) -> dict[str, Any]:
            lin, ang = self.linear_velocities, self.angular_velocities
            return {
                "stamp_ns": int(self.stamp_ns[i]),
                "t": (int(self.stamp_ns[i]) - self.time_origin_ns) / 1e9,
                "position": self.positions[i].tolist(),
                "orientation_xyzw": self.orientations_xyzw[i].tolist(),
                "linear_velocity": None if lin is None else lin[i].tolist(),
                "angular_velocity": None if ang is None else ang[i].tolist(),
            }

        return {
            "source": self.source,
            "topic": self.topic,
            "frame_id": self.frame_id,
            "child_frame_id": self.child_frame_id,
            "convention": _CONVENTION,
            "time_origin_ns": self.time_origin_ns,
            "samples": [row(i) for i in range(len(self.stamp_ns))],
        }


def _optional(rows: list[Any] | None) -> NDArray[np.float64] | None:
    return None if rows is None else np.array(rows, dtype=np.float64)


def write_odometry(path: str | Path, log: OdometryLog) -> Path:
    return write_json_atomic(path, log.to_dict())


def read_odometry(path: str | Path) -> OdometryLog:
    """Read back :func:`write_odometry`; errors name the file and the key."""
    p = Path(path)
    data = read_json(p)
    try:
        samples = data["samples"]
        velocities = {
            key: None
            if any(s.get(key) is None for s in samples) or not samples
            else [s[key] for s in samples]
            for key in ("linear_velocity", "angular_velocity")
        }
        return OdometryLog(
            source=str(data["source"]),
            frame_id=str(data["frame_id"]),
            child_frame_id=str(data["child_frame_id"]),
            time_origin_ns=int(data["time_origin_ns"]),
            stamp_ns=np.array([int(s["stamp_ns"]) for s in samples], dtype=np.int64),
            positions=np.array([s["position"] for s in samples], dtype=np.float64),
            orientations_xyzw=np.array([s["orientation_xyzw"] for s in samples], dtype=np.float64),
            linear_velocities=_optional(velocities["linear_velocity"]),
            angular_velocities=_optional(velocities["angular_velocity"]),
            topic=data.get("topic"),
        )
    except KeyError as exc:
        raise InputFileError(p, f"lacks the key {exc.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputFileError(p, f"is not an odometry log: {exc}") from None
