"""`tadreamer extract` through the CLI: ROS 1 and ROS 2 bags the test writes, and broken inputs."""

import json
import re
import struct

import numpy as np
import pytest
from typer.testing import CliRunner

from tadreamer.cli import app
from tadreamer.frames import M_START_CAM, make_transform
from tadreamer.io.ros_messages import PointFieldSpec
from tadreamer.io.ros_messages.tf import TF_MSGTYPE, StampedTransform, build_tf_message
from tadreamer.io.rosbag_writer import BagWriter
from tadreamer.types import Intrinsics

runner = CliRunner()
T0 = 1_650_000_000 * 10**9
PERIOD = 100_000_000
ODIN_FIELDS = [PointFieldSpec("x", 0, 7), PointFieldSpec("y", 4, 7), PointFieldSpec("z", 8, 7),
               PointFieldSpec("intensity", 12, 2), PointFieldSpec("confidence", 13, 4),
               PointFieldSpec("offset_time", 15, 7)]  # fmt: skip


def _odin_cloud_bytes(k: int, n: int) -> bytes:
    """The Odin1's packed 19-byte points, packed by hand: confidence = 0, 5, 10, …; intensity = k."""
    return b"".join(struct.pack("<fffBHf", i, -i, 0.5 * i, k, 5 * i, 0.001 * i) for i in range(n))


def write_bag(path, storage=None, *, n=10, image_encoding="rgb8", cloud_msgs=True, tf=False):
    with BagWriter(path, storage) as bag:
        f = bag.factory
        if tf:  # camera optical frame at base_link, LiDAR 10 cm above it with FLU axes
            transforms = [
                StampedTransform("base_link", "cam", T0, make_transform(M_START_CAM)),
                StampedTransform("base_link", "odin1_lidar", T0, make_transform(None, [0, 0, 0.1])),
            ]
            bag.write("/tf_static", TF_MSGTYPE, T0, build_tf_message(f, transforms))
        K = Intrinsics(20.0, 20.0, 8.0, 6.0, 16, 12)
        bag.write("/odin1/camera_info", "sensor_msgs/msg/CameraInfo", T0, f.camera_info(K, T0, "cam"))
        if not cloud_msgs:
            bag.add_topic("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2")
        for k in range(n):
            t = T0 + k * PERIOD
            if cloud_msgs:
                cloud = f.pointcloud2({a: np.zeros(1, np.float32) for a in "xyz"}, t, "odin1_lidar")
                cloud.fields = [f._new("sensor_msgs/msg/PointField", name=s.name, offset=s.offset,
                                       datatype=s.datatype, count=s.count) for s in ODIN_FIELDS]  # fmt: skip
                cloud.point_step, cloud.width, cloud.row_step = 19, 20, 19 * 20
                cloud.data = np.frombuffer(_odin_cloud_bytes(k, 20), np.uint8)
                bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", t, cloud)
            image = f.image(np.full((12, 16, 3), k, np.uint8), "rgb8", t + 10_000_000, "cam")
            image.encoding = image_encoding
            bag.write("/odin1/image_undistort", "sensor_msgs/msg/Image", t + 10_000_000, image)
            odom = f.odometry(t, "odom", "base_link", (k, 0.0, 0.0))
            bag.write("/odin1/odometry", "nav_msgs/msg/Odometry", t, odom)
    return path


def _error_line(result) -> str:
    assert result.exit_code != 0
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1, result.output
    assert lines[0].startswith("error: ")
    return lines[0]


@pytest.mark.parametrize(("name", "storage"), [("r1.bag", None), ("r2", "sqlite3"), ("r2", "mcap")])
def test_extract_ros1_and_ros2_with_window_and_confidence(tmp_path, name, storage):
    bag = write_bag(tmp_path / name, storage)
    out = tmp_path / "obs"
    args = ["extract", str(bag), "--out", str(out), "--start", "0.25", "--duration", "0.4"]
    result = runner.invoke(app, [*args, "--min-confidence", "50"])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output and "4 × 16×12 color" in result.output
    frames = json.loads((out / "frames.json").read_text())
    assert len(frames["frames"]) == 4  # images logged at k·0.1 + 0.01 s: k = 3…6 in [0.25, 0.65)
    measured = json.loads((out / "measured.json").read_text())
    assert measured["frame_id"] == "odin1_lidar"
    assert measured["stamp_ns"] == T0 + 3 * PERIOD  # 10 ms before the first image
    assert measured["points"] == 10 and measured["min_confidence"] == 50  # confidence 50 … 95
    assert (out / "camera.json").is_file() and (out / "odometry.json").is_file()


def test_default_confidence_threshold_applies(tmp_path):
    bag = write_bag(tmp_path / "a.bag", n=2)
    result = runner.invoke(app, ["extract", str(bag), "-o", str(tmp_path / "obs")])
    assert result.exit_code == 0, result.output
    measured = json.loads((tmp_path / "obs" / "measured.json").read_text())
    assert measured["min_confidence"] == 30 and measured["points"] == 14  # 30, 35, …, 95


def test_unknown_topic_lists_the_topics(tmp_path):
    bag = write_bag(tmp_path / "a.bag", n=2)
    result = runner.invoke(
        app, ["extract", str(bag), "--out", str(tmp_path / "obs"), "--cloud-topic", "/velodyne"]
    )
    line = _error_line(result)
    assert "cloud topic '/velodyne' is not in the bag" in line
    for topic in ("/odin1/camera_info (sensor_msgs/msg/CameraInfo, 1 msgs)",
                  "/odin1/cloud_raw (sensor_msgs/msg/PointCloud2, 2 msgs)",
                  "/odin1/image_undistort (sensor_msgs/msg/Image, 2 msgs)",
                  "/odin1/odometry (nav_msgs/msg/Odometry, 2 msgs)"):  # fmt: skip
        assert topic in line
    assert not (tmp_path / "obs").exists()


def test_truncated_bag(tmp_path):
    data = write_bag(tmp_path / "full.bag").read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    line = _error_line(runner.invoke(app, ["extract", str(cut), "--out", str(tmp_path / "obs")]))
    assert f"{cut}: not a readable ROS bag" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.bag", "full.bag"]


def test_unsupported_encoding(tmp_path):
    bag = write_bag(tmp_path / "a", "mcap", n=3, image_encoding="yuv422")
    line = _error_line(runner.invoke(app, ["extract", str(bag), "--out", str(tmp_path / "obs")]))
    assert "image topic '/odin1/image_undistort': unsupported image encoding 'yuv422'" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]


def test_empty_topic(tmp_path):
    bag = write_bag(tmp_path / "a", "sqlite3", n=2, cloud_msgs=False)
    line = _error_line(runner.invoke(app, ["extract", str(bag), "--out", str(tmp_path / "obs")]))
    assert "cloud topic '/odin1/cloud_raw' has no messages" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]


def test_refuses_non_empty_output_and_bad_values(tmp_path):
    bag = write_bag(tmp_path / "a.bag", n=2)
    out = tmp_path / "obs"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    line = _error_line(runner.invoke(app, ["extract", str(bag), "--out", str(out)]))
    assert "exists and is not empty; pass --force" in line
    assert (out / "keep.txt").read_text() == "mine"
    line = _error_line(
        runner.invoke(app, ["extract", str(bag), "--out", str(tmp_path / "x"), "--duration", "0"])
    )
    assert "duration must be > 0 s" in line
    line = _error_line(
        runner.invoke(app, ["extract", str(tmp_path / "nope.bag"), "--out", str(tmp_path / "x")])
    )
    assert "nope.bag: bag not found" in line
    result = runner.invoke(app, ["extract", str(bag), "--out", str(out), "--force"])
    assert result.exit_code == 0 and not (out / "keep.txt").exists()


def test_help_explains_defaults():
    result = runner.invoke(app, ["extract", "--help"])
    assert result.exit_code == 0
    flat = re.sub(r"[\s│]+", " ", result.output)  # undo rich's wrapping inside the option panel
    for text in ("/odin1/cloud_raw", "/odin1/image_undistort", "/odin1/odometry", "camera_info topic beside",
                 "--min-confidence", "Default: 30", "--force"):  # fmt: skip
        assert text in flat


def test_extrinsics_from_tf_static_and_the_instruction(tmp_path):
    bag = write_bag(tmp_path / "a.bag", n=3, tf=True)
    out = tmp_path / "obs"
    result = runner.invoke(app, ["extract", str(bag), "-o", str(out), "--instruction", "go to the door"])
    assert result.exit_code == 0, result.output
    assert "extrinsics  T_cam_sensor from /tf_static: cam → base_link → odin1_lidar" in result.output
    assert "world       T_world_start from the odometry (world = 'odom')" in result.output
    assert "warning" not in result.output
    assert (out / "instruction.txt").read_text() == "go to the door\n"
    observation = json.loads((out / "observation.json").read_text())
    assert observation["extrinsics"]["source"] == "tf_static"
    # The LiDAR's FLU axes are start's: a 10 cm lift, and 10 cm back: odometry says 10 m/s, and the
    # cloud is 10 ms older than the first image.
    assert np.allclose(observation["T_start_sensor"], make_transform(None, [-0.1, 0, 0.1]), atol=1e-9)


def test_unknown_extrinsics_warn_loudly(tmp_path):
    bag = write_bag(tmp_path / "a.bag", n=2)
    result = runner.invoke(app, ["extract", str(bag), "-o", str(tmp_path / "obs")])
    assert result.exit_code == 0, result.output
    assert "extrinsics  T_cam_sensor unknown: identity assumed" in result.output
    assert "warning: sensor extrinsics unknown: the bag has no /tf_static" in result.output
    assert "note: WARNING" not in result.output


def test_extrinsics_options(tmp_path):
    bag = write_bag(tmp_path / "a.bag", n=2, tf=True)
    args = ["extract", str(bag), "-o"]
    result = runner.invoke(app, [*args, str(tmp_path / "a"), "--t-cam-sensor", "0, 0.1, 0.2, 0, 0, 0, 1"])
    assert result.exit_code == 0, result.output
    assert "T_cam_sensor given on the command line" in result.output
    assert "overrides the chain in /tf_static" in result.output
    extrinsics = json.loads((tmp_path / "a" / "observation.json").read_text())["extrinsics"]
    assert extrinsics["source"] == "given" and extrinsics["T_cam_sensor"][1][3] == 0.1
    for bad, message in [("1 2 3", "expected 7 finite numbers"), ("0 0 0 0 0 0 0", "zero or non-finite norm"),
                         ("a b c d e f g", "expected 7 finite numbers")]:  # fmt: skip
        line = _error_line(runner.invoke(app, [*args, str(tmp_path / "x"), "--t-cam-sensor", bad]))
        assert "--t-cam-sensor" in line and message in line
    with_file = [*args, str(tmp_path / "x"), "--extrinsics", str(tmp_path / "e.json")]
    line = _error_line(runner.invoke(app, with_file))
    assert f"{tmp_path / 'e.json'}: file not found" in line
    (tmp_path / "e.json").write_text('{"T_cam_sensor": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}')
    line = _error_line(runner.invoke(app, with_file))
    assert "e.json: T_cam_sensor must have shape (4, 4), but got (3, 4)" in line
    line = _error_line(runner.invoke(app, [*with_file, "--t-cam-sensor", "0 0 0 0 0 0 1"]))
    assert "not both" in line
    line = _error_line(runner.invoke(app, [*args, str(tmp_path / "x"), "--tf-topic", "/tf"]))
    assert "tf topic '/tf' is not in the bag" in line
    assert not (tmp_path / "x").exists()


def test_output_below_a_file_is_one_line(tmp_path):
    bag = write_bag(tmp_path / "a.bag", n=2)
    (tmp_path / "file").write_text("x")
    line = _error_line(runner.invoke(app, ["extract", str(bag), "-o", str(tmp_path / "file" / "obs")]))
    assert f"{tmp_path / 'file'} is a file, not a folder" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bag", "file"]
