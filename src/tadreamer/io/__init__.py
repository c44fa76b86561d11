"""File I/O: point clouds, waypoints, ROS bags, video, run directories. All writes are atomic."""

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
from tadreamer.io.rundir import RunDirectory
from tadreamer.io.waypoints import read_waypoints, write_waypoints

__all__ = [
    "CLOUD_SUFFIXES",
    "RunDirectory",
    "atomic_path",
    "ensure_not_input",
    "prepare_output_dir",
    "read_cloud",
    "read_json",
    "read_waypoints",
    "staged_directory",
    "write_bytes_atomic",
    "write_cloud",
    "write_json_atomic",
    "write_text_atomic",
    "write_waypoints",
]
