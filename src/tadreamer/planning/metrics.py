"""Trajectory quality figures, each defined once (units in the key names).

- ``length_m``: Σ |Δp| over samples. ``duration_s``: last − first sample time.
- ``energy_j``: Σ P_mode · Δt over sample intervals (mode of the interval's first sample;
  take-off and landing count as air).
- ``min_clearance_m``: over ground samples the body-band distance, over air samples the 3-D
  signed distance (both to obstacle surfaces, without the radius). Lower is worse.
- ``max_speed_mps`` / ``max_acceleration_mps2``: per mode, 3-D norms.
- ``max_ground_curvature_inv_m``: planar κ = |vₓa_y − v_ya_x| / |v|³ over moving ground samples.
- ``max_side_slip_deg``: angle between yaw and the planar velocity over moving ground samples.
- ``max_yaw_rate_radps``: per mode, finite differences of the sampled yaw.
- ``max_ground_height_error_m``: max |z − h(x, y) − ride_height| over ground samples.
- ``waypoint_deviation_m``: distance from each prepared waypoint to the nearest sample (max, mean),
  and ``max_waypoint_shift_m`` how far preparation moved a waypoint horizontally.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from tadreamer.planning.config import RobotConfig
from tadreamer.planning.mapping import PlanningMap
from tadreamer.types import Event, Mode, Trajectory

__all__ = ["trajectory_metrics"]


def trajectory_metrics(
    traj: Trajectory, world: PlanningMap, robot: RobotConfig, prepared, pieces
) -> dict[str, Any]:
    """The metrics dictionary saved in the trajectory JSON (see module docstring)."""
    t, P, V, A, yaw = traj.t, traj.position, traj.velocity, traj.acceleration, traj.yaw
    ground = np.array([m is Mode.GROUND for m in traj.modes])
    air = ~ground
    dt = np.diff(t)
    power = np.where(ground[:-1], robot.power.ground, robot.power.air)
    speed = np.linalg.norm(V, axis=1)
    accel = np.linalg.norm(A, axis=1)
    planar = np.hypot(V[:, 0], V[:, 1])
    moving = ground & (planar >= robot.planner.moving_speed)

    clearance = np.full(len(t), np.inf)
    if ground.any():
        clearance[ground] = world.band.query(P[ground])[0]
    if air.any():
        clearance[air] = world.esdf.query(P[air])[0]
    kappa = np.abs(V[:, 0] * A[:, 1] - V[:, 1] * A[:, 0])[moving] / np.maximum(planar[moving], 1e-12) ** 3
    slip = np.abs(np.angle(np.exp(1j * (yaw[moving] - np.arctan2(V[moving, 1], V[moving, 0])))))
    rate = np.abs(np.gradient(np.unwrap(yaw), t)) if len(t) > 1 else np.zeros(len(t))
    h_err = 0.0
    if ground.any():
        h, _ = world.terrain.height_at(P[ground])
        h_err = float(np.max(np.abs(P[ground, 2] - h - robot.ride_height)))
    tree = cKDTree(P)
    refs = np.array([w.position for w in prepared])
    dev, _ = tree.query(refs)

    def mx(values: np.ndarray, mask: np.ndarray) -> float:
        return float(values[mask].max()) if mask.any() else 0.0

    return {
        "length_m": float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1))),
        "duration_s": float(t[-1] - t[0]),
        "energy_j": float(np.sum(power * dt)),
        "time_ground_s": float(np.sum(dt[ground[:-1]])),
        "time_air_s": float(np.sum(dt[air[:-1]])),
        "min_clearance_m": float(clearance.min()),
        "min_clearance_ground_m": float(clearance[ground].min()) if ground.any() else None,
        "min_clearance_air_m": float(clearance[air].min()) if air.any() else None,
        "max_speed_mps": {"ground": mx(speed, ground), "air": mx(speed, air)},
        "max_acceleration_mps2": {"ground": mx(accel, ground), "air": mx(accel, air)},
        "max_yaw_rate_radps": {"ground": mx(rate, ground), "air": mx(rate, air)},
        "max_ground_curvature_inv_m": float(kappa.max()) if len(kappa) else 0.0,
        "max_side_slip_deg": math.degrees(float(slip.max())) if len(slip) else 0.0,
        "max_ground_height_error_m": h_err,
        "takeoffs": sum(1 for e in traj.events if e is Event.TAKEOFF),
        "landings": sum(1 for e in traj.events if e is Event.LAND),
        "waypoint_deviation_m": {"max": float(dev.max()), "mean": float(dev.mean())},
        "max_waypoint_shift_m": float(max(w.moved for w in prepared)),
        "optimizer_iterations": int(sum(p.iterations for p in pieces)),
        "samples": len(t),
    }
