"""Decoders for the ROS messages a robot records: one module per message family.

They take the message objects rosbags deserialises (or anything with the same attributes)
and raise :class:`MessageDecodeError` when a message's own description is inconsistent.
"""

from tadreamer.io.ros_messages.camera_info import CameraInfoMessage, decode_camera_info
from tadreamer.io.ros_messages.common import MessageDecodeError, frame_id, stamp_ns
from tadreamer.io.ros_messages.image import (
    RAW_ENCODINGS,
    ImageMessage,
    decode_compressed_image,
    decode_image,
    decode_image_message,
)
from tadreamer.io.ros_messages.odometry import OdometrySample, OdometryTrack, decode_odometry
from tadreamer.io.ros_messages.pointcloud2 import (
    DATATYPES,
    CloudMessage,
    PointFieldSpec,
    decode_pointcloud2,
    pointcloud2_dtype,
)

__all__ = [
    "DATATYPES",
    "RAW_ENCODINGS",
    "CameraInfoMessage",
    "CloudMessage",
    "ImageMessage",
    "MessageDecodeError",
    "OdometrySample",
    "OdometryTrack",
    "PointFieldSpec",
    "decode_camera_info",
    "decode_compressed_image",
    "decode_image",
    "decode_image_message",
    "decode_odometry",
    "decode_pointcloud2",
    "frame_id",
    "pointcloud2_dtype",
    "stamp_ns",
]
