"""sensor_msgs/CameraInfo → Intrinsics (K, image size, distortion model and coefficients)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.io.ros_messages.common import MessageDecodeError, frame_id, stamp_ns
from tadreamer.types import Intrinsics

__all__ = ["CameraInfoMessage", "decode_camera_info"]


@dataclass(frozen=True)
class CameraInfoMessage:
    """Intrinsics of the camera that published ``frame_id`` at ``stamp_ns``."""

    intrinsics: Intrinsics
    stamp_ns: int
    frame_id: str


def decode_camera_info(msg: Any) -> CameraInfoMessage:
    """Read K (row-major 3×3), width, height, distortion_model and D.

    ROS 1 names the arrays ``K``/``D``, ROS 2 ``k``/``d``; both are accepted. An all-zero K
    (an uncalibrated camera) is an error rather than a made-up focal length.
    """
    K = np.asarray(_field(msg, "k"), dtype=np.float64).reshape(-1)
    if K.size != 9:
        raise MessageDecodeError(f"CameraInfo K must have 9 values, but got {K.size}")
    if not np.any(K):
        raise MessageDecodeError("CameraInfo K is all zeros (the camera is not calibrated)")
    D = tuple(float(v) for v in np.asarray(_field(msg, "d"), dtype=np.float64).reshape(-1))
    try:
        intrinsics = Intrinsics(
            fx=K[0],
            fy=K[4],
            cx=K[2],
            cy=K[5],
            width=int(msg.width),
            height=int(msg.height),
            distortion_model=str(msg.distortion_model),
            distortion=D,
        )
    except ValidationError as exc:
        raise MessageDecodeError(f"CameraInfo is not a usable pinhole camera: {exc}") from None
    return CameraInfoMessage(intrinsics, stamp_ns(msg), frame_id(msg))


def _field(msg: Any, name: str) -> Any:
    for candidate in (name, name.upper()):
        if hasattr(msg, candidate):
            return getattr(msg, candidate)
    raise MessageDecodeError(f"CameraInfo message has no {name!r} field")
