"""Flight-controller setpoints of a planned trajectory: PX4 arrays and MAVLink packets.

Trajectories are in ``world`` (ENU-like, z up). PX4 and MAVLink use local NED: x north, y east,
z down, yaw clockwise from north (:func:`tadreamer.frames.enu_to_ned`, ``yaw_enu_to_ned``).
The file contracts (trajectory JSON, CSV, ROS bag) live in :mod:`tadreamer.io.trajectory`.
"""

from __future__ import annotations

import io
import struct

import numpy as np

from tadreamer._deps import require
from tadreamer.frames import FloatArray, enu_to_ned, yaw_enu_to_ned
from tadreamer.types import Trajectory

__all__ = [
    "PX4_CSV_COLUMNS",
    "encode_set_position_target_local_ned",
    "mavlink_stream",
    "px4_csv",
    "px4_setpoints",
]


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


#: Columns of :func:`px4_csv`: TrajectorySetpoint fields in local NED, plus the sample's mode.
PX4_CSV_COLUMNS = (
    "timestamp_us", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s",
    "ax_m_s2", "ay_m_s2", "az_m_s2", "yaw_rad", "yawspeed_rad_s", "mode",
)  # fmt: skip


def px4_csv(traj: Trajectory) -> str:
    """:func:`px4_setpoints` as CSV text, one row per sample (:data:`PX4_CSV_COLUMNS`): NED metres,
    m/s, m/s², yaw clockwise from north; ``mode`` is ``ground`` or ``air`` (PX4 has no such field)."""
    sp = px4_setpoints(traj)
    numbers = np.column_stack([sp["position"], sp["velocity"], sp["acceleration"], sp["yaw"], sp["yawspeed"]])
    numbers = numbers + 0.0  # no "-0.000000"
    buf = io.StringIO()
    buf.write(",".join(PX4_CSV_COLUMNS) + "\n")
    for stamp, row, mode in zip(sp["timestamp_us"], numbers, traj.modes, strict=True):
        buf.write(f"{int(stamp)}," + ",".join(f"{v:.6f}" for v in row) + f",{mode.value}\n")
    return buf.getvalue()


def mavlink_stream(traj: Trajectory, *, tlog: bool = False, **ids: int) -> bytes:
    """The SET_POSITION_TARGET_LOCAL_NED packets of :func:`encode_set_position_target_local_ned`
    (``ids``: its system and component ids) as one byte stream, as a serial or UDP link carries it.

    ``tlog=True`` writes the telemetry-log layout QGroundControl and pymavlink read (``*.tlog``):
    each packet preceded by its time as a big-endian 64-bit count of microseconds (here the sample's
    time from the trajectory's start)."""
    packets = encode_set_position_target_local_ned(traj, **ids)
    if not tlog:
        return b"".join(packets)
    stamps = np.round(traj.t * 1e6).astype(np.int64)
    return b"".join(struct.pack(">Q", int(t)) + p for t, p in zip(stamps, packets, strict=True))
