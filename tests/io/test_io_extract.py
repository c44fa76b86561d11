"""`extract()` on Odin1-like bags written by the test (ROS 1, ROS 2 sqlite3 and mcap)."""

import json

import numpy as np
import pytest
from PIL import Image

from tadreamer.errors import InputFileError
from tadreamer.frames import Frame
from tadreamer.io.clouds import read_cloud
from tadreamer.io.extract import ExtractOptions, camera_info_candidate, extract
from tadreamer.io.ros_messages import PointFieldSpec
from tadreamer.io.rosbag_writer import BagWriter
from tadreamer.types import Intrinsics

T0 = 1_700_000_000 * 10**9
PERIOD = 100_000_000  # 10 Hz, ns
N_POINTS = 50
#: Odin1's packed 19-byte point: x, y, z f32, intensity u8, confidence u16, offset_time f32.
ODIN_FIELDS = [
    PointFieldSpec("x", 0, 7),
    PointFieldSpec("y", 4, 7),
    PointFieldSpec("z", 8, 7),
    PointFieldSpec("intensity", 12, 2),
    PointFieldSpec("confidence", 13, 4),
    PointFieldSpec("offset_time", 15, 7),
]
STORAGES = {"ros1": "odin.bag", "sqlite3": "odin", "mcap": "odin"}


def write_odin_bag(
    path,
    storage,
    *,
    n=20,
    image_topics=("/odin1/image",),
    image="jpeg",
    confidence=True,
    camera_info="/odin1/camera_info",
    odometry="/odin1/odometry",
):
    """Cloud k: stamp T0 + k·PERIOD, every point's intensity = k, confidence 0, 2, …, 98.
    Image k: logged 5 ms after, stamped 40 ms after cloud k. Odometry k at x = 0.1·k."""
    rng = np.random.default_rng(7)
    with BagWriter(path, storage) as bag:
        f = bag.factory
        if camera_info:
            K = Intrinsics(30.0, 31.0, 16.0, 12.0, 32, 24)
            bag.write(camera_info, "sensor_msgs/msg/CameraInfo", T0, f.camera_info(K, T0, "odin1_cam"))
        for k in range(n):
            t = T0 + k * PERIOD
            cols = {a: rng.normal(size=N_POINTS).astype(np.float32) for a in "xyz"}
            cols["intensity"] = np.full(N_POINTS, k, np.uint8)
            fields = ODIN_FIELDS
            if confidence:
                cols["confidence"] = (2 * np.arange(N_POINTS)).astype(np.uint16)
            else:
                fields = [fl for fl in ODIN_FIELDS if fl.name != "confidence"]
            cols["offset_time"] = rng.random(N_POINTS).astype(np.float32)
            cloud = f.pointcloud2(cols, t, "odin1_lidar", fields=fields, point_step=19)
            bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", t + 3_000_000, cloud)
            rgb = np.full((24, 32, 3), 10 * k % 250, np.uint8)
            for topic in image_topics:
                stamp, log = t + 40_000_000, t + 5_000_000
                if image == "jpeg":
                    msg, kind = (
                        f.compressed_image(rgb, "rgb8; jpeg compressed bgr8", stamp, "odin1_cam"),
                        "Compressed",
                    )
                elif image == "depth":
                    depth = np.full((24, 32), 1.5 + 0.01 * k, np.float32)
                    msg, kind = f.image(depth, "32FC1", stamp, "odin1_cam"), ""
                else:
                    msg, kind = f.image(rgb, image, stamp, "odin1_cam", row_padding=4), ""
                bag.write(topic, f"sensor_msgs/msg/{kind}Image", log, msg)
            if odometry:
                odom = f.odometry(t, "odom", "base_link", (0.1 * k, 0.0, 0.0))
                bag.write(odometry, "nav_msgs/msg/Odometry", t + 1_000_000, odom)
    return path


@pytest.fixture(scope="module")
def odin_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return {s: write_odin_bag(root / s / name, s) for s, name in STORAGES.items()}


def _json(path):
    return json.loads(path.read_text())


@pytest.mark.parametrize("storage", sorted(STORAGES))
def test_extract_everything(odin_bags, tmp_path, storage):
    out = tmp_path / "obs"
    summary = extract(odin_bags[storage], out)
    assert summary.bag_kind == ("ros1" if storage == "ros1" else "ros2")
    assert sorted(p.name for p in out.iterdir()) == [
        "camera.json", "extract.json", "frames", "frames.json",
        "measured.json", "measured.ply", "odometry.json",
    ]  # fmt: skip
    frames = _json(out / "frames.json")
    assert len(frames["frames"]) == 20 and summary.frame_count == 20
    assert frames["time_origin_ns"] == T0 + 40_000_000
    assert np.allclose([r["t"] for r in frames["frames"]], np.arange(20) * 0.1)
    assert frames["frames"][3]["file"] == "frames/000003.png"
    png = np.asarray(Image.open(out / "frames" / "000003.png"))
    assert png.shape == (24, 32, 3) and abs(int(png[5, 5, 0]) - 30) <= 3
    # The first image is at +40 ms: cloud 0 (40 ms before) beats cloud 1 (60 ms after).
    cloud = read_cloud(out / "measured.ply")
    assert cloud.frame is Frame.SENSOR
    assert set(cloud.attributes) == {"intensity", "confidence", "offset_time"}
    assert np.all(cloud.attributes["intensity"] == 0)
    assert len(cloud) == 35 and cloud.attributes["confidence"].min() == 30  # default minimum 30
    measured = _json(out / "measured.json")
    assert measured["frame_id"] == "odin1_lidar" and measured["stamp_ns"] == T0
    assert measured["t"] == pytest.approx(-0.04)
    assert [f["name"] for f in measured["fields"]] == [f.name for f in ODIN_FIELDS]
    assert measured["low_confidence_dropped"] == 15 and measured["min_confidence"] == 30
    camera = _json(out / "camera.json")
    assert Intrinsics.from_dict(camera) == Intrinsics(30.0, 31.0, 16.0, 12.0, 32, 24, "plumb_bob", (0.0,) * 5)
    assert camera["topic"] == "/odin1/camera_info" and camera["frame_id"] == "odin1_cam"
    odometry = _json(out / "odometry.json")
    assert len(odometry["samples"]) == 20 and odometry["frame_id"] == "odom"
    assert odometry["samples"][4]["position"] == pytest.approx([0.4, 0.0, 0.0])
    assert odometry["samples"][0]["t"] == pytest.approx(-0.04)
    assert _json(out / "extract.json")["notes"] == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["obs"]  # no temp folder left


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_window_and_min_confidence(odin_bags, tmp_path, storage):
    options = ExtractOptions(start_s=0.45, duration_s=0.5, min_confidence=90)
    summary = extract(odin_bags[storage], tmp_path / "obs", options)
    frames = _json(tmp_path / "obs" / "frames.json")
    # Images are logged at k·0.1 + 0.005 s: the window [0.45, 0.95) holds k = 5…9.
    assert summary.frame_count == 5
    assert frames["time_origin_ns"] == T0 + 5 * PERIOD + 40_000_000
    cloud = read_cloud(tmp_path / "obs" / "measured.ply")
    assert np.all(cloud.attributes["intensity"] == 5)  # cloud 5 is 40 ms before image 5
    assert sorted(cloud.attributes["confidence"].tolist()) == [90, 92, 94, 96, 98]
    assert summary.odom_count == 5
    everything = extract(odin_bags[storage], tmp_path / "all", ExtractOptions(min_confidence=0))
    assert everything.cloud_points == N_POINTS


def test_image_topic_fallback_and_encodings(tmp_path):
    both = write_odin_bag(
        tmp_path / "both.bag", "ros1", n=3, image_topics=("/odin1/image", "/odin1/image_undistort")
    )
    assert extract(both, tmp_path / "a").image_topic == "/odin1/image_undistort"
    assert (
        extract(both, tmp_path / "b", ExtractOptions(image_topic="/odin1/image")).image_topic
        == "/odin1/image"
    )
    bgr = write_odin_bag(tmp_path / "bgr", "sqlite3", n=2, image="bgr8")
    extract(bgr, tmp_path / "c")
    png = np.asarray(Image.open(tmp_path / "c" / "frames" / "000001.png"))
    assert png.shape == (24, 32, 3) and np.all(png == 10)


def test_depth_image_topic_writes_16_bit_millimetres(tmp_path):
    bag = write_odin_bag(tmp_path / "depth.bag", "ros1", n=3, image="depth")
    summary = extract(bag, tmp_path / "obs")
    assert summary.image_kind == "depth"
    frames = _json(tmp_path / "obs" / "frames.json")
    assert frames["depth_scale"] == 1000.0 and frames["encoding"] == "32FC1"
    png = np.asarray(Image.open(tmp_path / "obs" / "frames" / "000002.png"))
    assert png.dtype == np.uint16 and np.all(png == 1520)


def test_missing_optional_topics_are_notes(tmp_path):
    bag = write_odin_bag(tmp_path / "bare", "mcap", n=3, camera_info=None, odometry=None, confidence=False)
    summary = extract(bag, tmp_path / "obs", ExtractOptions(min_confidence=50))
    assert sorted(p.name for p in (tmp_path / "obs").iterdir()) == [
        "extract.json", "frames", "frames.json", "measured.json", "measured.ply",
    ]  # fmt: skip
    notes = " | ".join(summary.notes)
    assert "no odometry" in notes and "no camera.json" in notes and "no confidence field" in notes
    assert summary.cloud_points == N_POINTS


def test_camera_info_found_by_namespace(tmp_path):
    bag = write_odin_bag(tmp_path / "ci.bag", "ros1", n=2, camera_info="/odin1/cam/info")
    assert extract(bag, tmp_path / "obs").camera_info_topic == "/odin1/cam/info"  # the only one
    assert (
        camera_info_candidate("/a/b/image_raw", ["/a/camera_info", "/a/b/camera_info"]) == "/a/b/camera_info"
    )
    assert camera_info_candidate("/a/b/image", ["/a/b/c/info", "/x/info"]) == "/a/b/c/info"
    assert camera_info_candidate("/a/image", ["/x/info", "/y/info"]) is None
    assert camera_info_candidate("/a/image", []) is None
    assert camera_info_candidate("/a/b/image_raw/compressed", ["/a/camera_info", "/a/b/camera_info"]) == (
        "/a/b/camera_info"
    )


def test_errors_name_the_bag_and_list_topics(odin_bags, tmp_path):
    bag = odin_bags["sqlite3"]
    with pytest.raises(InputFileError, match=r"cloud topic '/nope' is not in the bag; topics in the bag: .*"
                       r"/odin1/cloud_raw \(sensor_msgs/msg/PointCloud2, 20 msgs\)"):  # fmt: skip
        extract(bag, tmp_path / "obs", ExtractOptions(cloud_topic="/nope"))
    with pytest.raises(InputFileError, match="has type sensor_msgs/msg/PointCloud2, expected"):
        extract(bag, tmp_path / "obs", ExtractOptions(image_topic="/odin1/cloud_raw"))
    with pytest.raises(InputFileError, match="odometry topic '/odom' is not in the bag"):
        extract(bag, tmp_path / "obs", ExtractOptions(odom_topic="/odom"))
    with pytest.raises(InputFileError, match=r"start 9 s is past the end of the bag \(1\.9"):
        extract(bag, tmp_path / "obs", ExtractOptions(start_s=9))
    with pytest.raises(InputFileError, match="no point has confidence ≥ 1000"):
        extract(bag, tmp_path / "obs", ExtractOptions(min_confidence=1000))
    assert list(tmp_path.iterdir()) == []


def test_default_image_topics_missing(tmp_path):
    bag = write_odin_bag(tmp_path / "other.bag", "ros1", n=2, image_topics=("/cam/image",))
    expected = (
        r"default image topic '/odin1/image_undistort' or '/odin1/image' "
        r"is not in the bag; choose one with --image-topic; topics in the bag: /cam/image"
    )
    with pytest.raises(InputFileError, match=expected):
        extract(bag, tmp_path / "obs")


def test_output_folder_rules(odin_bags, tmp_path):
    bag = odin_bags["ros1"]
    out = tmp_path / "obs"
    out.mkdir()
    extract(bag, out, ExtractOptions(duration_s=0.2))  # an empty folder is fine
    with pytest.raises(InputFileError, match="not empty; pass --force"):
        extract(bag, out)
    (out / "stale.txt").write_text("old")
    summary = extract(bag, out, ExtractOptions(force=True))
    assert summary.frame_count == 20 and not (out / "stale.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["obs"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputFileError, match="not a folder"):
        extract(bag, tmp_path / "file")
    with pytest.raises(InputFileError, match="contain or replace the input bag"):
        extract(bag, bag.parent, ExtractOptions(force=True))
    ros2 = odin_bags["mcap"]
    with pytest.raises(InputFileError, match="contain or replace the input bag"):
        extract(ros2, ros2, ExtractOptions(force=True))
    assert ros2.is_dir() and bag.is_file()


def test_failure_midway_leaves_nothing(tmp_path):
    """A bad image after good ones: no output folder and no temp folder remain."""
    path = tmp_path / "bad.bag"
    with BagWriter(path) as bag:
        f = bag.factory
        good = f.image(np.zeros((4, 4, 3), np.uint8), "rgb8", T0, "cam")
        bad = f.image(np.zeros((4, 4, 3), np.uint8), "rgb8", T0 + PERIOD, "cam")
        bad.encoding = "yuv422"
        bag.write("/odin1/image", "sensor_msgs/msg/Image", T0, good)
        bag.write("/odin1/image", "sensor_msgs/msg/Image", T0 + PERIOD, bad)
        cols = {a: np.zeros(3, np.float32) for a in "xyz"}
        bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", T0, f.pointcloud2(cols, T0, "lidar"))
    with pytest.raises(
        InputFileError, match=r"bad\.bag: image topic '/odin1/image': unsupported image encoding 'yuv422'"
    ):
        extract(path, tmp_path / "obs")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.bag"]


def test_empty_topic_is_an_error(tmp_path):
    path = tmp_path / "empty_topic"
    with BagWriter(path, "sqlite3") as bag:
        bag.add_topic("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2")
        img = bag.factory.image(np.zeros((4, 4), np.uint8), "mono8", T0, "cam")
        bag.write("/odin1/image", "sensor_msgs/msg/Image", T0, img)
    with pytest.raises(InputFileError, match="cloud topic '/odin1/cloud_raw' has no messages"):
        extract(path, tmp_path / "obs")
