"""A replan's warm start: the previous trajectory as a piece's guide path (issue 20).

A replan goes over ground the last plan already optimised: its path from near the piece's start
to near its end is smooth and, unless the new map says otherwise, free. Used as the guide, the
optimiser starts from a curve with no corners (the searched guide's corners are what the first
iterations and the fallback round spend their time on). It is used only when it still fits: it
passes within :data:`REACH_CELLS` map cells of the piece's start, end and every reference, in
that order, and no point of it comes closer than the robot's radius to an obstacle of the
current map (what the hard checks accept; the optimiser then keeps its margin); otherwise the
piece is planned cold.
"""

from __future__ import annotations

import numpy as np

from tadreamer.frames import FloatArray
from tadreamer.planning.clearance import body_clearance
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.mapping import PlanningMap
from tadreamer.planning.search import air_checker, ground_checker
from tadreamer.planning.segments import Piece, PieceKind

__all__ = ["REACH_CELLS", "warm_guide"]

#: How near (map cells, at least 0.3 m) the previous path must pass the piece's ends and references.
REACH_CELLS = 3.0


def warm_guide(
    world: PlanningMap, piece: Piece, robot: RobotConfig, path: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """The guide polyline (K, 3) start → the previous ``path`` (M, 3, the map's frame, samples of
    the piece's mode) → end, and the references' arc lengths (R,) along it; None when ``path``
    does not fit the piece (see the module docstring)."""
    if len(path) < 2:
        return None
    reach = max(0.3, REACH_CELLS * world.terrain.grid.resolution)
    i0 = _nearest(path, piece.start, 0)
    i1 = _nearest(path, piece.end, i0)
    if i1 - i0 < 2 or _far(path[i0], piece.start, reach) or _far(path[i1], piece.end, reach):
        return None
    poly = np.vstack([piece.start[None], path[i0 + 1 : i1], piece.end[None]])
    poly = _thin(poly, 0.5 * world.terrain.grid.resolution)
    if not _free(world, piece, robot, poly):
        return None
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    ref_arc, k = [], 0
    for r in piece.references:
        j = _nearest(poly, r, k)
        if _far(poly[j], r, reach) or j in (0, len(poly) - 1):
            return None
        ref_arc.append(arc[j])
        k = j
    return poly, np.asarray(ref_arc, dtype=np.float64)


def _nearest(path: FloatArray, p: FloatArray, start: int) -> int:
    return start + int(np.argmin(np.linalg.norm(path[start:] - p[None], axis=1)))


def _far(a: FloatArray, b: FloatArray, reach: float) -> bool:
    return bool(np.linalg.norm(a - b) > reach)


def _thin(poly: FloatArray, spacing: float) -> FloatArray:
    """``poly`` without vertices closer than ``spacing`` m to the last kept one (ends kept)."""
    keep = [0]
    for i in range(1, len(poly) - 1):
        if np.linalg.norm(poly[i] - poly[keep[-1]]) >= spacing:
            keep.append(i)
    if np.linalg.norm(poly[-1] - poly[keep[-1]]) < 1e-9:
        keep.pop()
    keep.append(len(poly) - 1)
    return poly[keep]


def _free(world: PlanningMap, piece: Piece, robot: RobotConfig, poly: FloatArray) -> bool:
    """Every point of ``poly`` (sampled at half a cell) is at least the radius (and the tracking
    bound) from obstacles (in the air also high enough, as the air guide's check)."""
    opts = robot.planner
    clearance = body_clearance(robot, piece.mode)
    if piece.kind is PieceKind.GROUND:
        check = ground_checker(world, clearance)
    else:
        min_h = min(robot.air.min_flight_height, robot.takeoff_height) - opts.air_search_resolution
        check = air_checker(world, clearance, min_h)
    step = 0.5 * world.terrain.grid.resolution
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1] / step)) + 1))
    pts = np.column_stack([np.interp(s, arc, poly[:, d]) for d in range(3)])
    return bool(np.all(check(pts)))
