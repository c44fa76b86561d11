"""`extract()` on Odin1-like bags written by the test (ROS 1, ROS 2 sqlite3 and mcap)."""

import json

import numpy as np
import pytest
from PIL import Image

from tadreamer.errors import ConfigError, InputFileError
from tadreamer.frames import (
    M_START_CAM,
    Frame,
    invert_transform,
    make_transform,
    quaternion_from_rotation,
    rotation_from_rpy,
)
from tadreamer.io.clouds import read_cloud
from tadreamer.io.extract import ExtractOptions, camera_info_candidate, extract, read_extrinsics_file
from tadreamer.io.observation import T_CAM_START, T_START_CAM, read_observation
from tadreamer.io.ros_messages import PointFieldSpec
from tadreamer.io.ros_messages.tf import TF_MSGTYPE, StampedTransform, build_tf_message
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
#: Mounting on the robot: the camera's optical frame 5 cm ahead of and 10 cm above base_link (FLU),
#: the LiDAR 20 cm up, yawed 90° and pitched 0.1 rad. tf1-style leading slashes on purpose.
T_BASE_CAM = make_transform(M_START_CAM, [0.05, 0.0, 0.10])
T_BASE_LIDAR = make_transform(rotation_from_rpy(0.0, 0.1, np.pi / 2), [0.02, 0.01, 0.20])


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
    tf_static=False,
    provenance=None,
):
    """Cloud k: stamp T0 + k·PERIOD, every point's intensity = k, confidence 0, 2, …, 98.
    Image k: logged 5 ms after, stamped 40 ms after cloud k. Odometry k at x = 0.1·k (1 m/s).
    ``tf_static``: base_link → odin1_cam and base_link → odin1_lidar (T_BASE_CAM, T_BASE_LIDAR)."""
    rng = np.random.default_rng(7)
    with BagWriter(path, storage) as bag:
        f = bag.factory
        if tf_static:
            transforms = [StampedTransform("/base_link", "odin1_cam", T0, T_BASE_CAM),
                          StampedTransform("base_link", "/odin1_lidar", T0, T_BASE_LIDAR)]  # fmt: skip
            bag.write("/tf_static", TF_MSGTYPE, T0, build_tf_message(f, transforms))
        if provenance:
            bag.write("/tadreamer/provenance", "std_msgs/msg/String", T0,
                      bag.typestore.types["std_msgs/msg/String"](data=provenance))  # fmt: skip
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
        "camera.json", "extract.json", "frames", "frames.json", "measured.json",
        "measured.ply", "measured_start.ply", "observation.json", "odometry.json",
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
    notes = _json(out / "extract.json")["notes"]
    assert len(notes) == 2 and notes == _json(out / "observation.json")["notes"]
    assert notes[0].startswith("WARNING: sensor extrinsics unknown: the bag has no /tf_static")
    assert "child frame 'base_link'" in notes[1] and "taken to be the camera's start frame" in notes[1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["obs"]  # no temp folder left


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_window_and_min_confidence(odin_bags, tmp_path, storage):
    options = ExtractOptions(start_s=0.45, duration_s=0.5, min_confidence=90)
    summary = extract(odin_bags[storage], tmp_path / "obs", options)
    frames = _json(tmp_path / "obs" / "frames.json")
    # Images are logged at k·0.1 + 0.005 s: the window [0.45, 0.95) holds k = 5…9.
    assert summary.frame_count == 5
    assert frames["time_origin_ns"] == T0 + 5 * PERIOD + 40_000_000
    # The odometry sample before the first image lies before the window; it is still used.
    observation = read_observation(tmp_path / "obs")
    assert observation.world_source == "odometry"
    assert observation.T_world_start[:3, 3] == pytest.approx([0.54, 0.0, 0.0])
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
        "measured_start.ply", "observation.json",
    ]  # fmt: skip
    notes = " | ".join(summary.notes)
    assert "no odometry" in notes and "no camera.json" in notes and "no confidence field" in notes
    assert "WARNING: sensor extrinsics unknown" in notes and "T_world_start is the identity" in notes
    assert summary.cloud_points == N_POINTS
    observation = read_observation(tmp_path / "obs")
    assert observation.intrinsics is None and observation.instruction is None
    assert observation.extrinsics_source == observation.world_source == "identity-assumed"
    assert np.allclose(observation.T_start_sensor, T_START_CAM)
    assert np.allclose(observation.T_world_start, np.eye(4))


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


# --------------------------------------------------------------------------- extrinsics and world


def _translation(x, y, z):
    return make_transform(None, [x, y, z])


@pytest.mark.parametrize("storage", sorted(STORAGES))
def test_tf_static_extrinsics_and_world_pose(tmp_path, storage):
    """Known answer: the LiDAR reaches the camera through base_link; the robot drives at 1 m/s,
    so the cloud (40 ms before the first image) was measured 4 cm behind the start."""
    name = STORAGES[storage]
    bag = write_odin_bag(tmp_path / storage / name, storage, n=4, tf_static=True)
    summary = extract(bag, tmp_path / "obs", ExtractOptions(instruction="  go to the red box\n"))
    assert summary.extrinsics_source == "tf_static" and summary.tf_topic == "/tf_static"
    assert summary.extrinsics_detail == "odin1_cam → base_link → odin1_lidar"
    assert summary.world_source == "odometry" and summary.world_frame_id == "odom"
    assert summary.notes == ()
    obs = read_observation(tmp_path / "obs")
    T_cam_sensor = invert_transform(T_BASE_CAM) @ T_BASE_LIDAR
    doc = _json(tmp_path / "obs" / "observation.json")
    assert np.allclose(doc["extrinsics"]["T_cam_sensor"], T_cam_sensor, atol=1e-12)
    # World: the odometry frame; the start frame is the camera at the first image (x = 0.04).
    T_odom_base = lambda x: _translation(x, 0.0, 0.0)  # noqa: E731
    T_world_start = T_odom_base(0.04) @ T_BASE_CAM @ T_CAM_START
    assert np.allclose(obs.T_world_start, T_world_start, atol=1e-9)
    assert np.allclose(obs.T_world_start, _translation(0.09, 0.0, 0.10), atol=1e-9)
    # T_start_sensor includes the 4 cm the robot drove between the cloud and the first image.
    expected = invert_transform(T_world_start) @ T_odom_base(0.0) @ T_BASE_LIDAR
    assert np.allclose(obs.T_start_sensor, expected, atol=1e-9)
    assert np.allclose(obs.T_start_sensor, _translation(-0.04, 0, 0) @ T_START_CAM @ T_cam_sensor, atol=1e-9)
    assert "moved 0.040 m" in doc["motion"]["detail"]
    # The clouds agree with each other and with the raw sensor points mapped by hand.
    raw = read_cloud(tmp_path / "obs" / "measured.ply")
    start = read_cloud(tmp_path / "obs" / "measured_start.ply")
    assert raw.frame is Frame.SENSOR and start.frame is Frame.START
    assert np.allclose(start.points, raw.points @ expected[:3, :3].T + expected[:3, 3], atol=1e-9)
    assert np.allclose(obs.measured_in_start().points, start.points)
    world = obs.measured_in_world()
    assert world.frame is Frame.WORLD
    assert np.allclose(world.points, raw.points @ T_BASE_LIDAR[:3, :3].T + T_BASE_LIDAR[:3, 3], atol=1e-9)
    assert obs.instruction == "go to the red box"
    assert (tmp_path / "obs" / "instruction.txt").read_text() == "go to the red box\n"
    assert obs.camera_frame_id == "odin1_cam" and obs.measured_frame_id == "odin1_lidar"


def test_user_extrinsics_override_tf_static(tmp_path):
    bag = write_odin_bag(tmp_path / "a.bag", "ros1", n=2, tf_static=True)
    given = _translation(0.0, -0.06, -0.02)
    (tmp_path / "ext.toml").write_text(
        "[T_sensor_cam]\ntranslation = [0.0, 0.06, 0.02]\nquaternion_wxyz = [1, 0, 0, 0]\n"
    )
    summary = extract(bag, tmp_path / "a", ExtractOptions(extrinsics_file=tmp_path / "ext.toml"))
    assert summary.extrinsics_source == "file"
    assert any("overrides the chain in /tf_static" in n for n in summary.notes)
    doc = _json(tmp_path / "a" / "observation.json")
    assert np.allclose(doc["extrinsics"]["T_cam_sensor"], given)
    summary = extract(bag, tmp_path / "b", ExtractOptions(T_cam_sensor=given))
    assert summary.extrinsics_source == "given"
    assert np.allclose(_json(tmp_path / "b" / "observation.json")["extrinsics"]["T_cam_sensor"], given)
    with pytest.raises(ConfigError, match="not both"):
        ExtractOptions(extrinsics_file=tmp_path / "ext.toml", T_cam_sensor=given)


def test_tf_static_that_does_not_reach_the_cloud_frame(tmp_path):
    path = tmp_path / "a.bag"
    with BagWriter(path) as bag:
        f = bag.factory
        tf = [StampedTransform("base_link", "odin1_cam", T0, T_BASE_CAM)]
        bag.write("/tf_static", TF_MSGTYPE, T0, build_tf_message(f, tf))
        cols = {a: np.ones(3, np.float32) for a in "xyz"}
        bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", T0, f.pointcloud2(cols, T0, "lidar"))
        image = f.image(np.zeros((4, 4, 3), np.uint8), "rgb8", T0, "odin1_cam")
        bag.write("/odin1/image", "sensor_msgs/msg/Image", T0, image)
        # Odometry of the camera itself (optical axes), rolled 40° in its frame 'vo'.
        q = quaternion_from_rotation(rotation_from_rpy(0.7, 0.0, 0.0) @ M_START_CAM)
        odom = f.odometry(T0, "vo", "odin1_cam", (1, 2, 3), q)
        bag.write("/odin1/odometry", "nav_msgs/msg/Odometry", T0, odom)
    summary = extract(path, tmp_path / "obs")
    assert summary.extrinsics_source == "identity-assumed"
    warning = next(n for n in summary.notes if n.startswith("WARNING"))
    assert "/tf_static does not connect the camera frame 'odin1_cam' and the cloud frame 'lidar'" in warning
    assert "'lidar' not among its frames: base_link, odin1_cam" in warning
    assert any("40° from the z axis of the world frame 'vo'" in n for n in summary.notes)
    obs = read_observation(tmp_path / "obs")
    R = rotation_from_rpy(0.7, 0.0, 0.0)
    assert np.allclose(obs.T_world_start, make_transform(R, [1, 2, 3]), atol=1e-9)


def test_odometry_that_misses_the_first_image(tmp_path):
    path = tmp_path / "a.bag"
    with BagWriter(path) as bag:
        f = bag.factory
        cols = {a: np.ones(3, np.float32) for a in "xyz"}
        bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", T0, f.pointcloud2(cols, T0, "cam"))
        image = f.image(np.zeros((4, 4), np.uint8), "mono8", T0, "cam")
        bag.write("/odin1/image", "sensor_msgs/msg/Image", T0, image)
        late = T0 + 3 * 10**9
        odom = f.odometry(late, "odom", "cam", (1, 0, 0))
        bag.write("/odin1/odometry", "nav_msgs/msg/Odometry", late, odom)
    summary = extract(path, tmp_path / "obs")
    assert summary.extrinsics_source == "same-frame" and summary.world_source == "identity-assumed"
    assert any("does not reach the first image (nearest sample 3.000 s away)" in n for n in summary.notes)
    obs = read_observation(tmp_path / "obs")
    assert np.allclose(obs.T_world_start, np.eye(4)) and np.allclose(obs.T_start_sensor, T_START_CAM)


def test_a_simulated_bag_says_so(tmp_path):
    bag = write_odin_bag(tmp_path / "s.bag", "ros1", n=2, provenance="sim: tadreamer test bag")
    summary = extract(bag, tmp_path / "obs")
    assert summary.source == "sim"
    assert _json(tmp_path / "obs" / "extract.json")["provenance"] == "sim: tadreamer test bag"
    assert read_observation(tmp_path / "obs").source == "sim"
    assert _json(tmp_path / "obs" / "frames.json")["source"] == "sim"


def test_read_extrinsics_file_forms_and_errors(tmp_path):
    T = make_transform(rotation_from_rpy(0.1, -0.2, 0.3), [0.1, 0.2, 0.3])
    (tmp_path / "m.json").write_text(json.dumps({"T_cam_sensor": T.tolist()}))
    assert np.allclose(read_extrinsics_file(tmp_path / "m.json"), T)
    (tmp_path / "inv.json").write_text(json.dumps({"T_sensor_cam": invert_transform(T).tolist()}))
    assert np.allclose(read_extrinsics_file(tmp_path / "inv.json"), T)
    (tmp_path / "s.json").write_text(json.dumps({"T_start_sensor": (T_START_CAM @ T).tolist()}))
    assert np.allclose(read_extrinsics_file(tmp_path / "s.json"), T)
    (tmp_path / "w.json").write_text(json.dumps({"T_world_start": np.eye(4).tolist()}))
    with pytest.raises(InputFileError, match=r"w\.json: holds no sensor extrinsics: .* got T_world_start"):
        read_extrinsics_file(tmp_path / "w.json")
    (tmp_path / "q.json").write_text(json.dumps({"T_cam_sensor": {"quaternion": [0, 0, 0, 1]}}))
    with pytest.raises(InputFileError, match=r"q\.json: T_cam_sensor: say the quaternion order"):
        read_extrinsics_file(tmp_path / "q.json")
    with pytest.raises(InputFileError, match=r"nope\.json: file not found"):
        read_extrinsics_file(tmp_path / "nope.json")


def test_bad_extrinsics_file_fails_before_writing(tmp_path):
    bag = write_odin_bag(tmp_path / "a.bag", "ros1", n=2)
    (tmp_path / "bad.toml").write_text("[T_cam_sensor\n")
    with pytest.raises(InputFileError, match=r"bad\.toml: invalid TOML"):
        extract(bag, tmp_path / "obs", ExtractOptions(extrinsics_file=tmp_path / "bad.toml"))
    assert not (tmp_path / "obs").exists()


# --------------------------------------------------------------------------- the sample bag (examples/)


def _sample_bag_module():
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "make_sample_bag.py"
    spec = importlib.util.spec_from_file_location("make_sample_bag", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("name", "storage"), [("sample.bag", None), ("sample_ros2", "mcap")])
def test_the_sample_bag_gives_back_its_ground_truth(tmp_path, name, storage):
    from tadreamer.sim import CameraConfig, ToFConfig

    make = _sample_bag_module()
    small = {"camera": CameraConfig(64, 48), "tof": ToFConfig(width=40, height=30)}
    truth = make.make_sample_bag(tmp_path / name, storage=storage, frames=3, **small)
    summary = extract(truth.path, tmp_path / "obs", ExtractOptions(instruction=truth.instruction))
    assert summary.source == "sim" and summary.frame_count == 3 and summary.extrinsics_source == "tf_static"
    obs = read_observation(tmp_path / "obs")
    assert obs.source == "sim" and obs.intrinsics is not None
    assert np.allclose(obs.intrinsics.K, CameraConfig(64, 48).intrinsics.K)
    assert np.allclose(obs.T_world_start, truth.T_world_start, atol=1e-9)
    extrinsics = _json(tmp_path / "obs" / "observation.json")["extrinsics"]
    assert np.allclose(extrinsics["T_cam_sensor"], truth.T_cam_sensor)
    # The robot drives on an arc; odometry at 50 Hz is interpolated linearly: a few µm off.
    assert np.allclose(obs.T_start_sensor, truth.T_start_sensor, atol=2e-5)
    assert obs.instruction == truth.instruction
    # Deterministic: the same arguments write the same bytes.
    if storage is None:
        again = make.make_sample_bag(tmp_path / "again.bag", frames=3, **small)
        assert again.path.read_bytes() == truth.path.read_bytes()


def test_the_sample_bag_script_refuses_to_overwrite(tmp_path, capsys):
    make = _sample_bag_module()
    (tmp_path / "mine.bag").write_text("keep")
    assert make.main([str(tmp_path / "mine.bag"), "--frames", "1"]) == 1
    assert "mine.bag: exists; pass --force to replace it" in capsys.readouterr().err
    assert (tmp_path / "mine.bag").read_text() == "keep"
    assert make.main([str(tmp_path / "x.bag"), "--frames", "0"]) == 1
    assert "frames must be in [1, 100]" in capsys.readouterr().err


def test_a_tf_loop_that_does_not_close_fails_before_writing(tmp_path):
    path = tmp_path / "loop.bag"
    with BagWriter(path) as bag:
        f = bag.factory
        eye = np.eye(4)
        tf = [StampedTransform("a", "b", T0, _translation(1, 0, 0)),
              StampedTransform("b", "c", T0, eye), StampedTransform("c", "a", T0, eye)]  # fmt: skip
        bag.write("/tf_static", TF_MSGTYPE, T0, build_tf_message(f, tf))
        cols = {a: np.ones(3, np.float32) for a in "xyz"}
        bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", T0, f.pointcloud2(cols, T0, "c"))
        image = f.image(np.zeros((4, 4), np.uint8), "mono8", T0, "a")
        bag.write("/odin1/image", "sensor_msgs/msg/Image", T0, image)
    with pytest.raises(InputFileError, match=r"loop\.bag: tf topic '/tf_static': T_c_a .* contradicts"):
        extract(path, tmp_path / "obs")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loop.bag"]


def test_the_example_extrinsics_file_matches_the_sample_bag():
    from pathlib import Path

    make = _sample_bag_module()
    path = Path(__file__).resolve().parents[2] / "examples" / "sample_extrinsics.toml"
    expected = invert_transform(make.T_BASE_CAMERA) @ make.T_BASE_LIDAR
    assert np.allclose(read_extrinsics_file(path), expected, atol=1e-9)
