"""CameraInfo → Intrinsics and Odometry → pose track, for ROS 1 and ROS 2 message naming."""

import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from tadreamer.frames import quaternion_from_rotation, rotation_from_rpy
from tadreamer.io.ros_messages import (
    MessageDecodeError,
    OdometryTrack,
    decode_camera_info,
    decode_odometry,
)
from tadreamer.io.rosbag_writer import MessageFactory
from tadreamer.types import Intrinsics

STORES = {"ros1": Stores.ROS1_NOETIC, "ros2": Stores.ROS2_HUMBLE}


@pytest.fixture(params=sorted(STORES))
def factory(request) -> MessageFactory:
    return MessageFactory(get_typestore(STORES[request.param]))


def test_camera_info_to_intrinsics(factory):
    K = Intrinsics(612.5, 611.0, 319.25, 241.5, 640, 480, "plumb_bob", (0.1, -0.05, 0.001, 0.002, 0.0))
    msg = factory.camera_info(K, 1_500_000_000, "cam_optical")
    # ROS 1 spells the arrays K/D, ROS 2 k/d (the fixture runs both).
    out = decode_camera_info(msg)
    assert out.intrinsics == K
    assert (out.stamp_ns, out.frame_id) == (1_500_000_000, "cam_optical")
    assert out.intrinsics.hfov == pytest.approx(2 * math.atan(320 / 612.5))


def test_uncalibrated_camera_info_is_an_error(factory):
    msg = factory.camera_info(Intrinsics(1, 1, 0, 0, 4, 3), 0, "cam")
    for name in ("k", "K"):
        if hasattr(msg, name):
            getattr(msg, name)[:] = 0
    with pytest.raises(MessageDecodeError, match="not calibrated"):
        decode_camera_info(msg)


def test_camera_info_with_zero_size_is_an_error(factory):
    msg = factory.camera_info(Intrinsics(100, 100, 2, 2, 4, 4), 0, "cam")
    msg.width = 0
    with pytest.raises(MessageDecodeError, match="usable pinhole"):
        decode_camera_info(msg)


def test_odometry_samples_and_track(factory):
    R = rotation_from_rpy(0.1, -0.2, 1.3)
    q = quaternion_from_rotation(R)
    msgs = [
        factory.odometry(
            10 + i, "odom", "base_link", (i, 2.0, -1.0), tuple(q * 3.0), (0.5, 0, 0), (0, 0, 0.1)
        )
        for i in range(4)
    ]
    samples = [decode_odometry(m) for m in msgs]
    assert samples[0].frame_id == "odom" and samples[0].child_frame_id == "base_link"
    assert np.allclose(samples[0].orientation_xyzw, q)  # normalised
    track = OdometryTrack.from_samples(samples)
    assert len(track) == 4 and track.stamp_ns.tolist() == [10, 11, 12, 13]
    T = track.transforms()
    assert T.shape == (4, 4, 4)
    assert np.allclose(T[2, :3, :3], R) and np.allclose(T[2, :3, 3], [2, 2, -1])
    assert np.allclose(track.pose(3).matrix, T[3])
    assert np.allclose(track.linear_velocities[:, 0], 0.5)


def test_bad_odometry(factory):
    msg = factory.odometry(0, "odom", "base", (0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(MessageDecodeError, match="quaternion"):
        decode_odometry(msg)
    msg = factory.odometry(0, "odom", "base", (0, float("nan"), 0))
    with pytest.raises(MessageDecodeError, match="position"):
        decode_odometry(msg)
    a = decode_odometry(factory.odometry(0, "odom", "base", (0, 0, 0)))
    b = decode_odometry(factory.odometry(1, "map", "base", (0, 0, 0)))
    with pytest.raises(MessageDecodeError, match="changes frames"):
        OdometryTrack.from_samples([a, b])
    with pytest.raises(MessageDecodeError, match="no odometry"):
        OdometryTrack.from_samples([])
