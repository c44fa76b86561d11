"""Write a small sample bag in the Odin1 layout to try ``tadreamer extract`` on. SIMULATED DATA.

Everything in the bag comes from tadreamer's simulator (a scenario's world rendered by the sim
camera and ToF models), not from a robot; the bag says so on ``/tadreamer/provenance``
(std_msgs/String ``"sim: …"``), and ``tadreamer extract`` then labels its output
``"source": "sim"``. It is deterministic: the same arguments give the same messages.

    python examples/make_sample_bag.py sample.bag                 # ROS 1 (--force: replace it)
    python examples/make_sample_bag.py sample_ros2 --storage mcap # ROS 2 (sqlite3 is the default)
    tadreamer extract sample.bag --out obs/ --instruction "Go to the spot just behind the red box."

Topics, as an Odin1 module records them:

    /odin1/image_undistort  sensor_msgs/Image bgr8 320×240, 10 Hz, frame odin1_camera_optical
    /odin1/camera_info      sensor_msgs/CameraInfo (once)
    /odin1/cloud_raw        sensor_msgs/PointCloud2, Odin1's packed 19-byte points (x y z f32,
                            intensity u8, confidence u16, offset_time f32), 10 Hz, 30 ms before
                            each image, frame odin1_lidar (FLU axes)
    /odin1/odometry         nav_msgs/Odometry odom → odin1_base_link, 50 Hz, exact (no drift)
    /tf_static              odin1_base_link → odin1_camera_optical and → odin1_lidar
    /tadreamer/provenance   std_msgs/String, "sim: …"

The robot starts at the scenario's start pose and drives at 0.3 m/s while turning at 0.2 rad/s,
so the cloud (30 ms older than each image) and the images are taken from slightly different
poses, as on a moving robot. The camera sits 4 cm ahead of and 12 cm above base_link; the LiDAR
2 cm behind the camera, 5 cm above it, pitched 5° down. :func:`make_sample_bag` returns these
ground-truth transforms, so tests can check what ``extract`` recovers.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tadreamer.errors import TadreamerError
from tadreamer.frames import (
    M_START_CAM,
    invert_transform,
    make_transform,
    quaternion_from_rotation,
    rotation_from_rpy,
    rotation_from_yaw,
)
from tadreamer.io.ros_messages.tf import TF_MSGTYPE, StampedTransform, build_tf_message
from tadreamer.io.rosbag_writer import BagStorage, BagWriter
from tadreamer.sim import CameraConfig, ToFConfig, get_scenario, measure, render

#: Header stamp of the first image (ns).
T0 = 1_717_171_717 * 10**9
IMAGE_PERIOD_NS = 100_000_000
CLOUD_LEAD_NS = 30_000_000
ODOM_PERIOD_NS = 20_000_000
SPEED = 0.3  # m/s, along base_link x
YAW_RATE = 0.2  # rad/s
#: Mounting (T_parent_child: child points into the parent frame).
T_BASE_CAMERA = make_transform(M_START_CAM, [0.04, 0.0, 0.12])
T_BASE_LIDAR = make_transform(rotation_from_rpy(0.0, math.radians(5.0), 0.0), [0.02, 0.0, 0.17])
#: The ToF's optical frame (OpenCV axes) in the LiDAR's FLU frame.
T_LIDAR_TOF = make_transform(M_START_CAM)
#: The Odin1 cloud_raw layout: x, y, z f32, intensity u8, confidence u16, offset_time f32.
ODIN1_FIELDS = (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 2), ("confidence", 13, 4),
                ("offset_time", 15, 7))  # fmt: skip
PROVENANCE = (
    "sim: tadreamer examples/make_sample_bag.py, scenario {scenario}, seed {seed}; SIMULATED, not a recording"
)


@dataclass(frozen=True)
class SampleBag:
    """What was written, with the ground truth ``extract`` should recover."""

    path: Path
    scenario: str
    frames: int
    T_world_start: np.ndarray  # start = the camera (FLU axes) at the first image, in the sim world
    T_cam_sensor: np.ndarray  # the LiDAR in the camera's optical frame
    T_start_sensor: np.ndarray  # the first cloud's LiDAR pose in start (mounting and motion)
    instruction: str


def base_pose(T_world_base0: np.ndarray, t: float) -> np.ndarray:
    """T_world_base at ``t`` s after the first image: an arc at SPEED and YAW_RATE."""
    yaw0 = math.atan2(T_world_base0[1, 0], T_world_base0[0, 0])
    yaw = yaw0 + YAW_RATE * t
    radius = SPEED / YAW_RATE
    offset = radius * np.array([math.sin(yaw) - math.sin(yaw0), math.cos(yaw0) - math.cos(yaw), 0.0])
    return make_transform(rotation_from_yaw(yaw), T_world_base0[:3, 3] + offset)


def make_sample_bag(
    out: str | Path,
    *,
    storage: BagStorage | None = None,
    scenario: str = "red-box-1",
    frames: int = 5,
    seed: int = 0,
    camera: CameraConfig | None = None,
    tof: ToFConfig | None = None,
    force: bool = False,
) -> SampleBag:
    """Write the sample bag to ``out`` and return its ground truth. An existing ``out`` is an
    error, or with ``force`` replaced once the new bag is complete (written beside it first, so a
    failure leaves the old one as it was)."""
    if not 1 <= frames <= 100:
        raise ValueError(f"frames must be in [1, 100], but got {frames}")
    target = Path(out)
    if force and (target.exists() or target.is_symlink()):
        storage = storage or ("ros1" if target.suffix == ".bag" else None)
        staged = target.with_name(f".{target.stem}.tmp-{os.getpid()}{target.suffix}")
        _remove(staged)
        try:
            sample = make_sample_bag(
                staged, storage=storage, scenario=scenario, frames=frames, seed=seed, camera=camera, tof=tof
            )
            _remove(target)
            staged.rename(target)
        finally:
            _remove(staged)
        return dataclasses.replace(sample, path=target)
    world = get_scenario(scenario)
    camera = camera or CameraConfig()
    tof = tof or ToFConfig()
    K = camera.intrinsics
    rng = np.random.default_rng(seed)
    # The base pose that puts the camera at the scenario's start pose at the first image.
    T_world_camera0 = world.T_world_start @ make_transform(M_START_CAM)
    T_world_base0 = T_world_camera0 @ invert_transform(T_BASE_CAMERA)
    start_log = T0 - 200_000_000
    with BagWriter(out, storage) as bag:
        f = bag.factory
        text = PROVENANCE.format(scenario=scenario, seed=seed)
        provenance = bag.typestore.types["std_msgs/msg/String"](data=text)
        bag.write("/tadreamer/provenance", "std_msgs/msg/String", start_log, provenance)
        static = [StampedTransform("odin1_base_link", "odin1_camera_optical", start_log, T_BASE_CAMERA),
                  StampedTransform("odin1_base_link", "odin1_lidar", start_log, T_BASE_LIDAR)]  # fmt: skip
        bag.write("/tf_static", TF_MSGTYPE, start_log, build_tf_message(f, static))
        bag.write("/odin1/camera_info", "sensor_msgs/msg/CameraInfo", start_log,
                  f.camera_info(K, start_log, "odin1_camera_optical"))  # fmt: skip
        # Odometry from 0.2 s before the first image to the last one, exact.
        end = T0 + (frames - 1) * IMAGE_PERIOD_NS
        for stamp in range(start_log, end + 1, ODOM_PERIOD_NS):
            T = base_pose(T_world_base0, (stamp - T0) / 1e9)
            q = quaternion_from_rotation(T[:3, :3])
            twist = (SPEED, 0.0, 0.0), (0.0, 0.0, YAW_RATE)
            odom = f.odometry(stamp, "odom", "odin1_base_link", T[:3, 3], q, *twist)
            bag.write("/odin1/odometry", "nav_msgs/msg/Odometry", stamp + 1_000_000, odom)
        first_cloud_pose = None
        for k in range(frames):
            image_stamp = T0 + k * IMAGE_PERIOD_NS
            cloud_stamp = image_stamp - CLOUD_LEAD_NS
            # The cloud: the ToF measures the world from the LiDAR's pose at its stamp.
            T_world_lidar = base_pose(T_world_base0, (cloud_stamp - T0) / 1e9) @ T_BASE_LIDAR
            first_cloud_pose = T_world_lidar if first_cloud_pose is None else first_cloud_pose
            measured = measure(world.scene, T_world_lidar @ T_LIDAR_TOF, tof, rng)
            local = measured.cloud.transformed(invert_transform(T_world_lidar), "sensor")
            confidence = measured.cloud.attributes["confidence"]
            columns = {
                **{a: local.points[:, i].astype(np.float32) for i, a in enumerate("xyz")},
                "intensity": np.clip(np.rint(2.55 * confidence), 0, 255).astype(np.uint8),
                "confidence": np.rint(confidence).astype(np.uint16),
                "offset_time": np.zeros(len(local), np.float32),  # a ToF frame: every point at once
            }
            fields = [_field(*spec) for spec in ODIN1_FIELDS]
            cloud = f.pointcloud2(columns, cloud_stamp, "odin1_lidar", fields=fields, point_step=19)
            bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", cloud_stamp + 5_000_000, cloud)
            # The image from the camera's pose at its stamp.
            T_world_camera = base_pose(T_world_base0, (image_stamp - T0) / 1e9) @ T_BASE_CAMERA
            rgb = render(world.scene, K, T_world_camera).rgb
            image = f.image(rgb, "bgr8", image_stamp, "odin1_camera_optical")
            bag.write("/odin1/image_undistort", "sensor_msgs/msg/Image", image_stamp + 8_000_000, image)
    assert first_cloud_pose is not None
    T_cam_sensor = invert_transform(T_BASE_CAMERA) @ T_BASE_LIDAR
    return SampleBag(
        path=Path(out),
        scenario=scenario,
        frames=frames,
        T_world_start=world.T_world_start,
        T_cam_sensor=T_cam_sensor,
        T_start_sensor=invert_transform(world.T_world_start) @ first_cloud_pose,
        instruction=world.instruction,
    )


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _field(name: str, offset: int, datatype: int) -> object:
    from tadreamer.io.ros_messages import PointFieldSpec

    return PointFieldSpec(name, offset, datatype)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="bag to write: a .bag file (ROS 1) or a ROS 2 bag folder")
    parser.add_argument("--storage", choices=["ros1", "sqlite3", "mcap"], help="default: by the suffix")
    parser.add_argument("--scenario", default="red-box-1", help="tadreamer sim scenario (default red-box-1)")
    parser.add_argument("--frames", type=int, default=5, help="images and clouds, 0.1 s apart (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the ToF noise (default 0)")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")
    args = parser.parse_args(argv)
    if not args.force and (args.out.exists() or args.out.is_symlink()):
        print(f"error: {args.out}: exists; pass --force to replace it", file=sys.stderr)
        return 1
    try:
        sample = make_sample_bag(args.out, storage=args.storage, scenario=args.scenario, frames=args.frames,
                                 seed=args.seed, force=args.force)  # fmt: skip
    except (TadreamerError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {sample.path}: {sample.frames} frames of the '{sample.scenario}' scenario (SIMULATED)")
    print(f"  try: tadreamer extract {sample.path} --out obs/ --instruction {sample.instruction!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
