"""File I/O: point clouds, waypoints, ROS bags, video, run directories. All writes are atomic.

Heavy readers import their libraries (rosbags, PyAV) only when called.
"""

from tadreamer.io.atomic import (
    atomic_path,
    ensure_not_input,
    prepare_output_dir,
    read_json,
    staged_directory,
    write_bytes_atomic,
    write_json_atomic,
    write_text_atomic,
)
from tadreamer.io.clouds import CLOUD_SUFFIXES, read_cloud, write_cloud
from tadreamer.io.rosbag import Bag, open_bag
from tadreamer.io.rundir import RunDirectory
from tadreamer.io.video import SampledFrames, VideoInfo, probe_video, read_video, sample_frames, write_video
from tadreamer.io.waypoints import read_waypoints, write_waypoints

__all__ = [
    "CLOUD_SUFFIXES",
    "Bag",
    "RunDirectory",
    "SampledFrames",
    "VideoInfo",
    "atomic_path",
    "ensure_not_input",
    "open_bag",
    "prepare_output_dir",
    "probe_video",
    "read_cloud",
    "read_json",
    "read_video",
    "read_waypoints",
    "sample_frames",
    "staged_directory",
    "write_bytes_atomic",
    "write_cloud",
    "write_json_atomic",
    "write_text_atomic",
    "write_video",
    "write_waypoints",
]
