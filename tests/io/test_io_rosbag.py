"""Bags through rosbags: ROS 1 .bag, ROS 2 sqlite3 and mcap; paths, topics, broken files."""

import shutil

import numpy as np
import pytest

from tadreamer.errors import InputFileError
from tadreamer.io.ros_messages import decode_camera_info, decode_image, decode_odometry, decode_pointcloud2
from tadreamer.io.rosbag import open_bag, resolve_bag_path
from tadreamer.io.rosbag_writer import BagWriter
from tadreamer.types import Intrinsics, PointCloud

T0 = 1_700_000_000 * 10**9
STORAGES = {"ros1": "run.bag", "sqlite3": "run", "mcap": "run"}


def _write(path, storage, rng, n_msgs=5):
    cloud = PointCloud(rng.normal(size=(30, 3)), {"intensity": rng.random(30).astype(np.float32)}, "sensor")
    rgb = rng.integers(0, 256, (6, 8, 3)).astype(np.uint8)
    with BagWriter(path, storage) as bag:
        f = bag.factory
        bag.write(
            "/cam/info",
            "sensor_msgs/msg/CameraInfo",
            T0,
            f.camera_info(Intrinsics(9, 9, 4, 3, 8, 6), T0, "c"),
        )
        for i in range(n_msgs):
            t = T0 + i * 100_000_000
            bag.write(
                "/lidar", "sensor_msgs/msg/PointCloud2", t + 1, f.pointcloud2_from_cloud(cloud, t, "lidar")
            )
            bag.write("/cam/image", "sensor_msgs/msg/Image", t + 2, f.image(rgb, "rgb8", t, "c"))
            bag.write("/odom", "nav_msgs/msg/Odometry", t + 3, f.odometry(t, "odom", "base", (i, 0, 0)))
    return cloud, rgb


@pytest.fixture(params=sorted(STORAGES))
def bag_path(request, tmp_path, rng):
    path = tmp_path / STORAGES[request.param]
    expected = _write(path, request.param, rng)
    return path, request.param, expected


def test_round_trip_every_message_type(bag_path):
    path, storage, (cloud, rgb) = bag_path
    with open_bag(path) as bag:
        assert bag.kind == ("ros1" if storage == "ros1" else "ros2")
        topics = bag.topics
        assert list(topics) == ["/cam/image", "/cam/info", "/lidar", "/odom"]
        assert topics["/lidar"].msgtype == "sensor_msgs/msg/PointCloud2" and topics["/lidar"].count == 5
        assert bag.start_ns == T0
        lidar = list(bag.messages(["/lidar"]))
        assert [m.log_time_ns for m in lidar] == [T0 + i * 100_000_000 + 1 for i in range(5)]
        decoded = decode_pointcloud2(lidar[2].msg)
        assert np.allclose(decoded.cloud.points, cloud.points.astype(np.float32))
        assert decoded.stamp_ns == T0 + 200_000_000 and decoded.frame_id == "lidar"
        image = decode_image(next(iter(bag.messages(["/cam/image"]))).msg)
        assert np.array_equal(image.array, rgb)
        info = decode_camera_info(next(iter(bag.messages(["/cam/info"]))).msg)
        assert info.intrinsics.fx == 9
        odom = [decode_odometry(m.msg) for m in bag.messages(["/odom"], T0 + 150_000_000, T0 + 350_000_000)]
        assert [o.position[0] for o in odom] == [2.0, 3.0]


def test_ros2_bag_by_directory_metadata_or_storage_file(tmp_path, rng):
    for storage, suffix in (("sqlite3", ".db3"), ("mcap", ".mcap")):
        path = tmp_path / storage
        _write(path, storage, rng, n_msgs=2)
        storage_file = next(path.glob(f"*{suffix}"))
        for given in (path, path / "metadata.yaml", storage_file):
            with open_bag(given) as bag:
                assert bag.topics["/lidar"].count == 2
                assert sum(1 for _ in bag.messages(["/odom"])) == 2
        assert resolve_bag_path(path / "metadata.yaml") == (path, "ros2")


def test_require_topic_lists_what_exists(bag_path):
    path, _, _ = bag_path
    with open_bag(path) as bag:
        with pytest.raises(
            InputFileError,
            match=r"image topic '/nope' is not in the bag; topics in the bag: "
            r"/cam/image \(sensor_msgs/msg/Image, 5 msgs\); /cam/info",
        ):
            bag.require_topic("/nope", {"sensor_msgs/msg/Image"}, "image topic")
        with pytest.raises(
            InputFileError, match="has type nav_msgs/msg/Odometry, expected sensor_msgs/msg/Image"
        ):
            bag.require_topic("/odom", {"sensor_msgs/msg/Image"}, "image topic")
        assert bag.require_topic("/odom", {"nav_msgs/msg/Odometry"}, "odometry topic").count == 5


def test_bad_paths(tmp_path):
    with pytest.raises(InputFileError, match="bag not found"):
        open_bag(tmp_path / "missing.bag")
    (tmp_path / "empty.bag").write_bytes(b"")
    with pytest.raises(InputFileError, match="empty"):
        open_bag(tmp_path / "empty.bag")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(InputFileError, match=r"unrecognised bag format '\.txt'"):
        open_bag(tmp_path / "x.txt")
    (tmp_path / "folder").mkdir()
    with pytest.raises(InputFileError, match=r"no metadata\.yaml"):
        open_bag(tmp_path / "folder")
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 100)
    with (
        pytest.raises(InputFileError, match=r"junk\.bag: not a readable ROS bag"),
        open_bag(tmp_path / "junk.bag"),
    ):
        pass
    (tmp_path / "junk.mcap").write_bytes(b"garbage" * 50)
    with (
        pytest.raises(InputFileError, match=r"junk\.mcap: not a readable ROS bag"),
        open_bag(tmp_path / "junk.mcap"),
    ):
        pass


@pytest.mark.parametrize("fraction", [0.4, 0.9])
def test_truncated_bags_are_errors_naming_the_bag(bag_path, tmp_path, fraction):
    path, storage, _ = bag_path
    if storage == "ros1":
        cut = tmp_path / "cut.bag"
        data = path.read_bytes()
        cut.write_bytes(data[: int(len(data) * fraction)])
    else:
        cut = tmp_path / "cut"
        shutil.copytree(path, cut)
        storage_file = next(p for p in cut.iterdir() if p.suffix in (".db3", ".mcap"))
        data = storage_file.read_bytes()
        storage_file.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(InputFileError, match=r"cut.*: (not a readable ROS bag|the bag is corrupt)"):
        _read_everything(cut)


def _read_everything(path) -> int:
    with open_bag(path) as bag:
        return sum(1 for _ in bag.messages(list(bag.topics)))


def test_writer_never_overwrites_and_is_atomic(tmp_path, rng):
    path = tmp_path / "a.bag"
    _write(path, "ros1", rng, n_msgs=1)
    with pytest.raises(InputFileError, match="never overwrites"):
        BagWriter(path)
    failed = tmp_path / "b"

    def fail_midway() -> None:
        with BagWriter(failed, "mcap") as bag:
            bag.write(
                "/odom", "nav_msgs/msg/Odometry", T0, bag.factory.odometry(T0, "odom", "base", (0, 0, 0))
            )
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        fail_midway()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bag"]
    with pytest.raises(InputFileError, match=r"ROS 1 bags end in \.bag"):
        BagWriter(tmp_path / "c", "ros1")
