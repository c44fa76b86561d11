"""Exports of a planned trajectory: JSON, CSV, ROS bag (nav_msgs/Path), PX4 and MAVLink setpoints.

Trajectories are in ``world`` (ENU-like, z up). PX4 and MAVLink use local NED: x north, y east,
z down, yaw clockwise from north (:func:`tadreamer.frames.enu_to_ned`, ``yaw_enu_to_ned``).
All file writes are atomic.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer._deps import require
from tadreamer.frames import (
    FloatArray,
    enu_to_ned,
    quaternion_from_rotation,
    rotation_from_yaw,
    yaw_enu_to_ned,
)
from tadreamer.io.atomic import atomic_path, write_json_atomic, write_text_atomic
from tadreamer.types import Trajectory

__all__ = [
    "CSV_COLUMNS",
    "encode_set_position_target_local_ned",
    "px4_setpoints",
    "trajectory_csv",
    "write_path_bag",
    "write_trajectory_csv",
    "write_trajectory_json",
]

CSV_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw", "mode", "event")


def write_trajectory_json(path: str | Path, document: dict[str, Any]) -> Path:
    """The trajectory JSON contract ``{"robot", "samples", "metrics"}`` (see PlanResult.to_dict)."""
    return write_json_atomic(path, document)


def trajectory_csv(traj: Trajectory) -> str:
    """CSV text with one row per sample: t, position, velocity, acceleration, yaw, mode, event."""
    buf = io.StringIO()
    buf.write(",".join(CSV_COLUMNS) + "\n")
    num = np.column_stack([traj.t, traj.position, traj.velocity, traj.acceleration, traj.yaw])
    for row, mode, event in zip(num, traj.modes, traj.events, strict=True):
        buf.write(",".join(f"{v:.6f}" for v in row))
        buf.write(f",{mode.value},{'' if event is None else event.value}\n")
    return buf.getvalue()


def write_trajectory_csv(path: str | Path, traj: Trajectory) -> Path:
    return write_text_atomic(path, trajectory_csv(traj))


def _path_message(typestore: Any, traj: Trajectory, frame_id: str, ros1: bool) -> Any:
    T = typestore.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    Point, Quat = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    Pose, PoseStamped = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseStamped"]

    def header(t: float, seq: int) -> Any:
        stamp = Time(sec=int(t), nanosec=int(np.round((t - int(t)) * 1e9)) % 1_000_000_000)
        return (
            Header(seq=seq, stamp=stamp, frame_id=frame_id)
            if ros1
            else Header(stamp=stamp, frame_id=frame_id)
        )

    poses = []
    for i, (t, p, yaw) in enumerate(zip(traj.t, traj.position, traj.yaw, strict=True)):
        q = quaternion_from_rotation(rotation_from_yaw(float(yaw)))
        pose = Pose(
            position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=Quat(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        )
        poses.append(PoseStamped(header=header(float(t), i), pose=pose))
    return T["nav_msgs/msg/Path"](header=header(float(traj.t[0]), 0), poses=poses)


def write_path_bag(
    path: str | Path, traj: Trajectory, topic: str = "/tadreamer/path", frame_id: str = "world"
) -> Path:
    """One nav_msgs/Path message on ``topic``: a ROS 1 bag for ``*.bag``, else a rosbag2 directory."""
    from rosbags.typesys import Stores, get_typestore

    target = Path(path)
    stamp_ns = int(np.round(float(traj.t[0]) * 1e9))
    if target.suffix == ".bag":
        from rosbags.rosbag1 import Writer as Writer1

        ts = get_typestore(Stores.ROS1_NOETIC)
        msg = _path_message(ts, traj, frame_id, ros1=True)
        with atomic_path(target) as tmp:
            tmp.unlink()
            with Writer1(tmp) as writer:
                conn = writer.add_connection(topic, "nav_msgs/msg/Path", typestore=ts)
                writer.write(conn, stamp_ns, ts.serialize_ros1(msg, "nav_msgs/msg/Path"))
        return target
    from rosbags.rosbag2 import Writer as Writer2

    ts = get_typestore(Stores.ROS2_HUMBLE)
    msg = _path_message(ts, traj, frame_id, ros1=False)
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        raise FileExistsError(f"{target} exists; rosbag2 output must be a new directory")
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        bag_dir = staging / target.name
        with Writer2(bag_dir, version=9) as writer:
            conn = writer.add_connection(topic, "nav_msgs/msg/Path", typestore=ts)
            writer.write(conn, stamp_ns, ts.serialize_cdr(msg, "nav_msgs/msg/Path"))
        os.replace(bag_dir, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(staging)
    return target


def px4_setpoints(traj: Trajectory) -> dict[str, FloatArray]:
    """PX4 ``TrajectorySetpoint``-style arrays in local NED.

    ``timestamp_us`` (N,) int, ``position``/``velocity``/``acceleration`` (N, 3) NED,
    ``yaw`` (N,) rad clockwise from north wrapped to (−π, π], ``yawspeed`` (N,) rad/s.
    """
    yaw_ned = yaw_enu_to_ned(traj.yaw)
    yawspeed = -np.gradient(np.unwrap(traj.yaw), traj.t) if len(traj) > 1 else np.zeros(len(traj))
    return {
        "timestamp_us": np.round(traj.t * 1e6).astype(np.int64),
        "position": enu_to_ned(traj.position),
        "velocity": enu_to_ned(traj.velocity),
        "acceleration": enu_to_ned(traj.acceleration),
        "yaw": np.asarray(yaw_ned, dtype=np.float64),
        "yawspeed": yawspeed,
    }


#: MAV_FRAME_LOCAL_NED and a type mask that uses position, velocity, acceleration, yaw and yaw rate.
MAV_FRAME_LOCAL_NED = 1
TYPE_MASK_ALL = 0


def encode_set_position_target_local_ned(
    traj: Trajectory,
    target_system: int = 1,
    target_component: int = 1,
    source_system: int = 255,
    source_component: int = 190,
) -> list[bytes]:
    """MAVLink 2 SET_POSITION_TARGET_LOCAL_NED packets (bytes), one per sample (needs pymavlink).

    ``time_boot_ms`` is the sample time in ms; positions, velocities and accelerations are NED.
    """
    mavlink = require("pymavlink.dialects.v20.common", extra="px4", purpose="MAVLink setpoint encoding")
    mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    sp = px4_setpoints(traj)
    packets = []
    for i in range(len(traj)):
        p, v, a = sp["position"][i], sp["velocity"][i], sp["acceleration"][i]
        msg = mavlink.MAVLink_set_position_target_local_ned_message(
            int(sp["timestamp_us"][i] // 1000),
            target_system,
            target_component,
            MAV_FRAME_LOCAL_NED,
            TYPE_MASK_ALL,
            *map(float, p),
            *map(float, v),
            *map(float, a),
            float(sp["yaw"][i]),
            float(sp["yawspeed"][i]),
        )
        packets.append(bytes(msg.pack(mav)))
    return packets
