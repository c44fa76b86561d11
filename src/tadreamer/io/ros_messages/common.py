"""What every ROS message decoder shares: its error type and header time stamps."""

from __future__ import annotations

from typing import Any

import numpy as np

from tadreamer.errors import ValidationError

__all__ = ["MessageDecodeError", "byte_buffer", "frame_id", "stamp_ns"]


class MessageDecodeError(ValidationError):
    """A message's own description (fields, encoding, sizes) cannot be decoded.

    The bag layer adds the file and topic: ``bag: topic /x: <problem>``.
    """


def stamp_ns(msg: Any) -> int:
    """The message header's stamp in integer nanoseconds: rosbags gives ``sec``/``nanosec`` for
    ROS 1 and ROS 2 alike, a live rospy message ``secs``/``nsecs``."""
    stamp = msg.header.stamp
    if hasattr(stamp, "secs"):
        return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def frame_id(msg: Any) -> str:
    """The header's frame_id (the frame the message's data is expressed in)."""
    return str(msg.header.frame_id)


def byte_buffer(data: Any) -> np.ndarray:
    """A message's ``data`` (rosbags gives a uint8 array view; bytes or lists also occur) as
    a contiguous 1-D uint8 array, without copying when it already is one."""
    if isinstance(data, bytes | bytearray | memoryview):
        return np.frombuffer(data, dtype=np.uint8)
    return np.ascontiguousarray(np.asarray(data, dtype=np.uint8).reshape(-1))
