"""Imagined floor behind a measured obstacle: not trusted, so the planner keeps clear of it.

A forward-looking ToF sees an obstacle from one side only: the faces turned toward the robot.
What lies behind them was in no frame, and the planner's terrain takes the calibrated
imagination's floor there, where the measurement has none. When the imagination does not show
the obstacle (it arrived after the video's frame, or the video missed it) that floor runs right
up to the back of the measured faces, and a plan around the obstacle hugs its unseen side:
red-box-1+box seed 2 rounded the box that had arrived 0.10 m from its unseen back corner (the map
had its front and left faces only), square+person seed 1 passed the person 0.15 m from its
unseen back (the map had the half facing the robot); the judge found the 0.2 m body at 0.193 and
0.197 m. The new frames on the way did not show those sides: the 70° field of view looks ahead,
not beside the robot as it rounds the obstacle.

:func:`hidden_by_obstacles` marks the imagined points at floor and body height in the cells behind
a measured obstacle return (a return in the body's band above the floor measured next to it), on
its ray from the sensor that measured it up to :data:`HIDDEN_DEPTH_M` (x-y) beyond it, where no
measured return lies at floor level: there the terrain is
unknown to the planner (lethal for a rolling body, which keeps its radius from it) until a frame
sees that floor. In front of an obstacle nothing changes (what the rays crossed to reach it is
not behind it: the ToF's blind ring next to a face the robot looks at stays as it was);
imagined points above the body's band (an overhang) are kept. What this cannot do: where the
terrain fit interpolates across the removed band from floor on both sides (measured in front,
imagined beyond the band), the cells are filled again; the band is then no wider than the
obstacle's depth behind its faces would need, so an obstacle deeper than :data:`HIDDEN_DEPTH_M`
is kept clear of only as far as the band reaches.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from tadreamer.frames import FloatArray
from tadreamer.mission.measured_map import MeasuredMap
from tadreamer.planning import RobotConfig

__all__ = ["CELL_M", "HIDDEN_DEPTH_M", "STEP_M", "band_top", "hidden_by_obstacles", "not_hidden"]

#: How deep (m, x-y) behind a measured obstacle return imagined floor is not trusted: the depth of
#: the obstacles that arrive in the dynamic variants (a 0.5 m box, a person 0.5 m across). Chosen
#: on red-box-1+box seed 2 and square+person seed 1 (0.3 and 0.4 m left the person's back 0.24-0.25 m
#: from the plan, less than the body's 0.25 m clearance, in a first version that hid every cell
#: within the depth, in front of a face too: it cost red-box-2 seed 2 and square+person seed 5).
HIDDEN_DEPTH_M = 0.5
#: A return this much above the floor next to it is an obstacle to a rolling body (the loop's step).
STEP_M = 0.1
#: The cell (m) the floor and the obstacle returns are binned in (the planner's default resolution).
CELL_M = 0.1


def band_top(robot: RobotConfig) -> float:
    """The top (m above the floor) of the band a rolling body occupies: the band field's."""
    return float(robot.ride_height) + 0.5 * float(robot.body_height)


def not_hidden(points: FloatArray, measured: MeasuredMap, robot: RobotConfig) -> FloatArray:
    """``points`` (N, 3, ``world``) less the floor hidden behind the obstacles of ``measured``
    (each return as its own viewpoint saw it), for a rolling ``robot``'s band."""
    origins = measured.viewpoints[measured.viewpoint]
    hidden = hidden_by_obstacles(points, measured.points, origins, step=STEP_M, band_top=band_top(robot))
    return np.asarray(points[~hidden], dtype=np.float64)


def hidden_by_obstacles(
    imagined: FloatArray,
    measured: FloatArray,
    origins: FloatArray,
    *,
    step: float,
    band_top: float,
    depth: float = HIDDEN_DEPTH_M,
    cell: float = CELL_M,
) -> NDArray[np.bool_]:
    """Which ``imagined`` points (N, 3, ``world``) are floor hidden behind a measured obstacle.

    ``origins`` (M, 3) are the sensor origins that measured each of ``measured`` (M, 3, ``world``).
    Per ``cell`` of the measured cloud, the floor is its lowest return within one cell around; a
    return more than ``step`` above that floor and less than ``band_top`` above it is an obstacle
    return (what a rolling body hits), one at most ``step`` above it a floor return. An imagined
    point is hidden when its cell lies behind an obstacle return as its sensor saw it (on the ray
    beyond the return, up to ``depth``, x-y), holds neither kind of return, and the point lies
    below ``band_top`` above the floor nearest it (imagined obstacles higher up stay). Points
    outside the measured cloud's extent are never hidden."""
    out = np.zeros(len(imagined), dtype=bool)
    if len(imagined) == 0 or len(measured) == 0:
        return out
    lo = measured[:, :2].min(axis=0) - depth - cell
    shape = tuple(int(v) for v in np.floor((measured[:, :2].max(axis=0) + depth + cell - lo) / cell) + 1)
    mi = np.floor((measured[:, :2] - lo) / cell).astype(np.int64)
    zmin = np.full(shape, np.inf)
    np.minimum.at(zmin, (mi[:, 0], mi[:, 1]), measured[:, 2])
    floor = ndimage.minimum_filter(zmin, size=3, mode="nearest")
    height = measured[:, 2] - floor[mi[:, 0], mi[:, 1]]
    obstacle = np.zeros(shape, dtype=bool)
    hit = (height > step) & (height < band_top)
    obstacle[mi[hit, 0], mi[hit, 1]] = True
    if not obstacle.any():
        return out
    on_floor = np.zeros(shape, dtype=bool)
    on_floor[mi[height <= step, 0], mi[height <= step, 1]] = True
    hidden = _behind(measured[hit], origins[hit], lo, shape, depth, cell) & ~obstacle & ~on_floor
    ii = np.floor((imagined[:, :2] - lo) / cell).astype(np.int64)
    inside = np.all((ii >= 0) & (ii < np.asarray(shape)), axis=1)
    idx = ii[inside]
    # the floor nearest a hidden cell: the lowest measured return within the obstacle's reach
    reach = 2 * int(np.ceil(depth / cell)) + 1
    floor_near = ndimage.minimum_filter(zmin, size=reach, mode="nearest")
    low = imagined[inside, 2] < floor_near[idx[:, 0], idx[:, 1]] + band_top
    out[np.flatnonzero(inside)] = hidden[idx[:, 0], idx[:, 1]] & low
    return out


def _behind(
    points: FloatArray, origins: FloatArray, lo: FloatArray, shape: tuple[int, ...], depth: float, cell: float
) -> NDArray[np.bool_]:
    """Cells (``shape``, origin ``lo``) up to ``depth`` (m, x-y) beyond each of ``points`` along
    its ray from its sensor origin, in half-cell steps: what the return hid from that sensor."""
    ray = points[:, :2] - origins[:, :2]
    length = np.hypot(ray[:, 0], ray[:, 1])
    ok = length > 1e-6
    unit = ray[ok] / length[ok, None]
    start = points[ok, :2]
    out = np.zeros(shape, dtype=bool)
    for k in range(1, int(np.ceil(depth / (0.5 * cell))) + 1):
        at = np.floor((start + unit * (0.5 * cell * k) - lo) / cell).astype(np.int64)
        inside = np.all((at >= 0) & (at < np.asarray(shape)), axis=1)
        out[at[inside, 0], at[inside, 1]] = True
    return out
