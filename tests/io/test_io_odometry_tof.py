"""odometry.json and the ToF depth files: one writer and one reader each, round trips and clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tadreamer.errors import InputFileError
from tadreamer.io.images import IMAGE_SUFFIXES, image_files
from tadreamer.io.odometry import OdometryLog, read_odometry, write_odometry
from tadreamer.io.tof import TofImage, read_tof, tof_files, write_tof
from tadreamer.types import Intrinsics


def test_an_odometry_log_round_trips_with_and_without_velocities(tmp_path):
    stamps = np.array([1_000_000_000, 1_100_000_000])
    positions, quats = np.array([[0, 0, 0], [0.1, 0, 0]]), np.array([[0, 0, 0, 1.0]] * 2)
    sim = OdometryLog("sim", "world", "body", 1_000_000_000, stamps, positions, quats)
    back = read_odometry(write_odometry(tmp_path / "a.json", sim))
    assert back.linear_velocities is None and back.topic is None
    np.testing.assert_array_equal(back.positions, positions)
    np.testing.assert_allclose(back.t, [0.0, 0.1])
    v = np.ones((2, 3))
    bag = OdometryLog("bag", "odom", "base_link", 0, stamps, positions, quats, v, 2 * v, "/odom")
    back = read_odometry(write_odometry(tmp_path / "b.json", bag))
    assert back.topic == "/odom" and back.angular_velocities.tolist() == (2 * v).tolist()
    # both sources write the same fields
    a, b = (json.loads((tmp_path / n).read_text()) for n in ("a.json", "b.json"))
    assert set(a) == set(b) and set(a["samples"][0]) == set(b["samples"][0])


def test_an_odometry_file_without_a_key_names_it(tmp_path):
    (tmp_path / "odometry.json").write_text(json.dumps({"source": "sim", "samples": []}))
    with pytest.raises(InputFileError, match=r"odometry\.json.*lacks the key 'frame_id'"):
        read_odometry(tmp_path / "odometry.json")


def test_a_tof_image_round_trips_and_a_mismatched_shape_is_refused(tmp_path):
    K = Intrinsics.from_fov(np.radians(70.0), 8, 6)
    depth = np.linspace(0.5, 3.0, 48, dtype=np.float32).reshape(6, 8)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 0.0]
    confidence = np.ones((6, 8), np.float32)
    write_tof(tmp_path, TofImage(depth, K, T, confidence, details={"model": {"noise": 0.01}}))
    assert set(tof_files(tmp_path)) == {"depth_reference", "depth_camera"}
    back = read_tof(tmp_path)
    assert back is not None and back.source == "sim"
    np.testing.assert_array_equal(back.depth, depth)
    np.testing.assert_array_equal(back.T_start_tof, T)
    assert read_tof(tmp_path / "nothing") is None
    np.save(tmp_path / "tof_depth.npy", np.zeros((3, 3), np.float32))
    with pytest.raises(InputFileError, match=r"tof_depth.npy.*is \(3, 3\), but tof_camera.json says 6×8"):
        read_tof(tmp_path)


def test_one_image_suffix_table_includes_webp(tmp_path):
    for name in ("b.webp", "a.PNG", "c.txt", "d.jpeg"):
        (tmp_path / name).write_bytes(b"")
    assert ".webp" in IMAGE_SUFFIXES
    assert [p.name for p in image_files(tmp_path)] == ["a.PNG", "b.webp", "d.jpeg"]
