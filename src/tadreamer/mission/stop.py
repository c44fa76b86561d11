"""The stop of an object goal, refined once the object is measured (issue 20, item 6).

The calibrated route's end is only as good as the calibration far from the first frame (the
closed loop's misses on seeds 0-1 were the calibrated stop off by 0.7-0.9 m), but where it ends
*relative to the object* comes from the video itself: the robot stops at the object, or a
stand-off in front of it. So once the map shows the object, the stop is put back in front of it.

Rule (:func:`refine_stop`), all in ``world``, along the horizontal approach direction ``u`` (from
the calibrated route's last waypoint at least 1 m from its end to the end, as in
:mod:`tadreamer.planning.stop`):

1. **Object goal or not**: the calibrated imagined cloud has an object surface in the corridor
   ahead of the stop (:func:`surface_ahead`: points within ``radius`` across the approach line,
   from ``BACK_M`` behind the stop to ``AHEAD_M`` ahead, in the body's height band above the
   stop's ground or around a flying stop, at least ``MIN_POINTS`` within ``SLAB_M`` of the
   nearest). ``d_imagined`` is its distance along ``u`` (negative: the stop is in the object).
   None: a place, not an object goal; the stop stays.
2. **Measured**: the measured map has such a surface too, within ``MATCH_M`` of the imagined one
   (``d_measured``). None: the object is not measured yet; the stop stays.
3. **The stop**: ``stop + (d_measured − standoff) · u`` with ``standoff = max(d_imagined,
   radius + safety margin)``: the video's stand-off in front of the measured object, and a stop
   that lay on or in the object goes to the free pose next to it on the approach side (the body's
   clearance from it). The height stays (the loop has put a ground stop on the measured ground:
   it moves along the floor by BACK_M + the clearance at most).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tadreamer.frames import FloatArray
from tadreamer.planning import RobotConfig
from tadreamer.planning.stop import approach_reference, move_threshold
from tadreamer.types import Mode, Waypoint, Waypoints

__all__ = ["refine_stop", "surface_ahead"]

#: How far behind the stop (m, along the approach) an object surface may lie: a stop up to this
#: deep inside the object.
BACK_M = 0.8
#: How far ahead of the stop (m) an object still makes it an object goal (a stand-off).
AHEAD_M = 2.0
#: The measured surface must lie this near (m, along the approach) the imagined one.
MATCH_M = 1.0
#: A surface is at least this many points within this depth (m) of the nearest ones.
MIN_POINTS = 10
SLAB_M = 0.15
#: A ground stop's object points are this high (m) above its ground at least (floor noise of a
#: reconstruction stays below), and at most ``TOP_M``; a flying stop's within ``AIR_BAND_M``.
FLOOR_M = 0.25
TOP_M = 1.5
AIR_BAND_M = 0.8


def surface_ahead(
    points: FloatArray, stop: FloatArray, u: FloatArray, half_width: float, z_band: tuple[float, float]
) -> float | None:
    """Distance (m, along the unit horizontal ``u``) from ``stop`` to the nearest object surface
    among ``points`` (N, 3) in the corridor (see the module docstring), or None."""
    if len(points) == 0:
        return None
    rel = points[:, :2] - stop[None, :2]
    along = rel @ u
    across = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
    z = points[:, 2]
    in_band = (z >= z_band[0]) & (z <= z_band[1])
    sel = (across <= half_width) & in_band & (along >= -BACK_M) & (along <= AHEAD_M)
    a = np.sort(along[sel])
    if len(a) < MIN_POINTS:
        return None
    # the nearest a_i with MIN_POINTS points in [a_i, a_i + SLAB_M]: isolated noise is no surface
    ends = np.searchsorted(a, a + SLAB_M, side="right")
    dense = np.flatnonzero(ends - np.arange(len(a)) >= MIN_POINTS)
    return float(a[dense[0]]) if len(dense) else None


def _band(stop: Waypoint, robot: RobotConfig) -> tuple[float, float]:
    z = float(stop.position[2])
    if stop.mode is Mode.AIR:
        return z - AIR_BAND_M, z + AIR_BAND_M
    ground = z - robot.ride_height
    return ground + FLOOR_M, ground + TOP_M


def refine_stop(
    remaining: Waypoints,
    route: Waypoints,
    measured: FloatArray,
    imagined: FloatArray,
    robot: RobotConfig,
) -> tuple[Waypoints, str | None]:
    """``remaining`` (``world``, the stop last) with its stop put in front of the measured object
    (see the module docstring), and a note saying so; unchanged with None when the goal is no
    object, the object is not measured yet, or the stop moves less than a centimetre. ``route``
    is the whole calibrated route (its approach direction), ``measured`` the map's points and
    ``imagined`` the calibrated imagined cloud (both (N, 3) ``world``)."""
    stop = remaining[-1]
    s = np.asarray(stop.position, dtype=np.float64)
    clearance = move_threshold(robot)
    ref = approach_reference([*route.positions[:-1], s], clearance)
    if ref is None:
        return remaining, None
    d = s[:2] - ref[:2]
    u = d / np.linalg.norm(d)
    band = _band(stop, robot)
    d_imagined = surface_ahead(imagined, s, u, robot.radius, band)
    if d_imagined is None:
        return remaining, None
    d_measured = surface_ahead(measured, s, u, robot.radius, band)
    if d_measured is None or abs(d_measured - d_imagined) > MATCH_M:
        return remaining, None
    standoff = max(d_imagined, clearance)
    shift = d_measured - standoff
    if abs(shift) < 0.01:
        return remaining, None
    p = s.copy()
    p[:2] += shift * u
    moved = Waypoints(remaining.frame, (*remaining.items[:-1], dataclasses.replace(stop, position=p)))
    note = (
        f"object goal: the stop moved {shift:+.2f} m along the approach to "
        f"({p[0]:.2f}, {p[1]:.2f}), {standoff:.2f} m in front of the measured object "
        f"(the imagined one lay {d_imagined:.2f} m ahead of the calibrated stop, "
        f"the measured {d_measured:.2f} m)"
    )
    return moved, note
