import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tadreamer import frames
from tadreamer.errors import ValidationError


def test_start_cam_axes():
    # camera forward (z) is start forward (x); camera right (x) is start -y; camera down (y) is start -z
    assert np.allclose(frames.cam_to_start([0, 0, 1]), [[1, 0, 0]])
    assert np.allclose(frames.cam_to_start([1, 0, 0]), [[0, -1, 0]])
    assert np.allclose(frames.cam_to_start([0, 1, 0]), [[0, 0, -1]])
    assert np.isclose(np.linalg.det(frames.M_START_CAM), 1.0)


def test_cam_start_round_trip(rng):
    p = rng.normal(size=(50, 3))
    assert np.allclose(frames.start_to_cam(frames.cam_to_start(p)), p)


def test_transform_inverse_and_points(rng):
    R = Rotation.random(random_state=1).as_matrix()
    T = frames.make_transform(R, [1.0, -2.0, 0.5])
    p = rng.normal(size=(20, 3))
    back = frames.transform_points(frames.invert_transform(T), frames.transform_points(T, p))
    assert np.allclose(back, p)
    assert np.allclose(frames.invert_transform(T) @ T, np.eye(4))


def test_quaternion_ros_order():
    q = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]  # 90° about z, (x, y, z, w)
    R = frames.rotation_from_quaternion(q)
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(frames.quaternion_from_rotation(R), q)
    assert np.isclose(frames.yaw_from_rotation(R), np.pi / 2)


def test_camera_pose_to_start():
    # camera 1 is 2 m ahead of camera 0 along the optical axis
    T_cam0_cam1 = frames.make_transform(None, [0, 0, 2.0])
    T_start_cam1 = frames.camera_pose_cam_to_start(T_cam0_cam1)
    assert np.allclose(T_start_cam1[:3, 3], [2.0, 0, 0])
    # a point 1 m in front of camera 1 is 3 m ahead in start
    assert np.allclose(frames.transform_points(T_start_cam1, [0, 0, 1.0]), [[3.0, 0, 0]])


def test_enu_ned():
    assert np.allclose(frames.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    # facing east: ENU yaw 0, NED yaw +90°; facing north: ENU 90°, NED 0
    assert np.isclose(frames.yaw_enu_to_ned(0.0), np.pi / 2)
    assert np.isclose(frames.yaw_enu_to_ned(np.pi / 2), 0.0)


def test_wrap_angle():
    assert np.allclose(frames.wrap_angle([3 * np.pi, -3 * np.pi / 2, 0.1]), [np.pi, np.pi / 2, 0.1])


def test_bad_inputs_have_clear_messages():
    with pytest.raises(ValidationError, match=r"shape \(N, 3\), but got \(4, 2\)"):
        frames.as_points(np.zeros((4, 2)))
    with pytest.raises(ValidationError, match="1 non-finite row"):
        frames.as_points([[0, 0, np.nan], [1, 1, 1]])
    with pytest.raises(ValidationError, match="not a proper rotation"):
        frames.as_rotation(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValidationError, match="unknown frame 'map'"):
        frames.parse_frame("map")
    with pytest.raises(ValidationError, match="zero or non-finite norm"):
        frames.rotation_from_quaternion([0, 0, 0, 0])
