"""Waypoint preparation and the mission's pieces: rolling, take-off, flight, landing.

Ground waypoints are snapped onto the traversable terrain plus the ride height; air waypoints
are raised to the minimum flight height and pushed out of obstacles. The mission splits at mode
changes into mode segments (0-based, as in error messages). A ground→air change is an explicit
take-off: the robot stops at the last ground waypoint (lift-off point) and climbs vertically to
the take-off height. An air→ground change is an explicit landing: the robot flies to an approach
point above a checked landing cell near the next ground waypoint and descends vertically.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray
from tadreamer.planning.clearance import body_clearance, safe_clearance
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.diagnose import explain_air_block, explain_ground_block, explain_ground_cell
from tadreamer.planning.errors import PlanningInfeasibleError
from tadreamer.planning.mapping import PlanningMap
from tadreamer.planning.search import air_checker, air_path, ground_checker, ground_path, straight_leg_free
from tadreamer.planning.stop import (
    APPROACH_SIDE,
    NEAREST_FREE,
    approach_reference,
    approach_side_stop,
    is_object_goal,
    move_threshold,
    next_to_obstacle,
)
from tadreamer.types import Mode, Waypoints

__all__ = [
    "Piece",
    "PieceKind",
    "PreparedWaypoint",
    "free_air_point",
    "ground_components",
    "ground_leg",
    "guide_path",
    "layout_pieces",
    "mode_runs",
    "prepare_waypoints",
]


class PieceKind(str, Enum):
    """What a piece of the mission does: roll, fly, or the vertical take-off / landing between."""

    GROUND = "ground"
    AIR = "air"
    TAKEOFF = "takeoff"
    LAND = "land"

    @property
    def mode(self) -> Mode:
        """The robot's mode during the piece (take-off and landing are flown)."""
        return Mode.GROUND if self is PieceKind.GROUND else Mode.AIR

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True, eq=False)
class PreparedWaypoint:
    """Input waypoint ``index`` moved to where the robot can be: ``position`` (3,) m (the map's
    frame). ``inserted`` marks a waypoint the mode repair added (``index`` is then that of the
    input waypoint before it, ``original`` its own position). ``placed`` says how the stop of an
    object goal was placed (:mod:`.stop`; empty for every other waypoint)."""

    index: int
    original: FloatArray
    position: FloatArray
    yaw: float | None
    mode: Mode
    inserted: bool = False
    placed: str = ""

    @property
    def moved(self) -> float:
        """Horizontal distance (m) the waypoint was moved to a free / traversable place."""
        return float(np.linalg.norm(self.position[:2] - self.original[:2]))


@dataclass(frozen=True, eq=False)
class Piece:
    """One piece of the mission, from ``start`` to ``end`` (3,) m, at rest at both ends.

    ``references`` (K, 3) are the soft waypoints in between (input indices ``ref_indices``,
    yaws ``ref_yaws``, NaN = none); ``end_yaw`` the yaw asked for at ``end`` (NaN = none);
    ``segment`` is the mode segment it belongs to, which spans input waypoints ``first``…``last``.
    """

    kind: PieceKind
    segment: int
    first: int
    last: int
    start: FloatArray
    end: FloatArray
    references: FloatArray
    ref_indices: tuple[int, ...]
    ref_yaws: FloatArray
    end_yaw: float = float("nan")

    @property
    def mode(self) -> Mode:
        return self.kind.mode

    def blocked(self, reason: str) -> PlanningInfeasibleError:
        return PlanningInfeasibleError(self.segment, self.mode, self.first, self.last, reason)


def mode_runs(modes: tuple[Mode, ...]) -> list[tuple[Mode, list[int]]]:
    """Maximal runs of equal mode: [(mode, [waypoint indices])]."""
    runs: list[tuple[Mode, list[int]]] = []
    for i, m in enumerate(modes):
        if runs and runs[-1][0] is m:
            runs[-1][1].append(i)
        else:
            runs.append((m, [i]))
    return runs


def _nearest_cell(world: PlanningMap, xy: FloatArray, ok: np.ndarray, radius: float) -> FloatArray | None:
    """Centre (2,) of the nearest cell within ``radius`` m of ``xy`` where ``ok`` (nx, ny) holds."""
    grid = world.terrain.grid
    c = grid.index(xy[None])[0]
    r = math.ceil(radius / grid.resolution)
    lo = np.maximum(c - r, 0)
    hi = np.minimum(c + r + 1, np.asarray(grid.shape))
    win = ok[lo[0] : hi[0], lo[1] : hi[1]]
    if not win.any():
        return None
    ii, jj = np.nonzero(win)
    centers = grid.center_of(np.stack([ii + lo[0], jj + lo[1]], axis=1))
    d = np.linalg.norm(centers - xy[None, :2], axis=1)
    best = int(np.argmin(d))
    return centers[best] if d[best] <= radius else None


def _on_level(world: PlanningMap, xy: FloatArray, ground_z: float, robot: RobotConfig) -> np.ndarray:
    """Cells (nx, ny) on the ground a ground waypoint asks for: the pieces of ground
    (:func:`ground_components`, joined by steps of at most ``ground.max_step``) near ``xy`` (the
    landing search radius) that hold a cell within ``ground.max_step`` of the height nearest
    ``ground_z`` (its height less the ride height) there. A waypoint moved out of an obstacle
    stays on its own ground, however uneven: red-box-2's stop, 0.1 m below the (imagined) floor
    in front of the box, went to the nearest free cell, the box's top 0.66 m higher (within the
    height tolerance), the landing followed it there and the robot came down into the box. (A
    band of heights about the best match instead kept it off a nearer floor cell 0.17 m up.)
    When even the best match lies more than the body's height (``body_height``) off, there is
    none: on red-box-2 seed 7 the floor in front of the box was in no frame (the robot hovered at
    1 m, the ToF's lower field edge 2 m ahead), the terrain ramped up from the few returns there
    onto the box's top, and the only free ground within reach of the stop was that top, 0.74 m
    above the stop's ground: the robot landed on it, into the box."""
    radius = robot.landing.search_radius
    label = ground_components(world, robot, xy, radius)
    t = world.terrain
    grid = t.grid
    c = grid.index(np.asarray(xy, dtype=np.float64)[None, :2])[0]
    r = math.ceil(radius / grid.resolution)
    lo = np.maximum(c - r, 0)
    hi = np.minimum(c + r + 1, np.asarray(grid.shape))
    win = (slice(lo[0], hi[0]), slice(lo[1], hi[1]))
    off = np.abs(t.height[win] - ground_z)
    lab = label[win]
    usable = (lab > 0) & np.isfinite(off)
    if not usable.any():
        return np.zeros(grid.shape, dtype=bool)
    best = float(off[usable].min())
    if best > robot.body_height:  # another level (a box top), not the ground the waypoint asks for
        return np.zeros(grid.shape, dtype=bool)
    near = usable & (off <= best + robot.ground.max_step)
    return np.isin(label, np.unique(lab[near]))


def prepare_waypoints(world: PlanningMap, waypoints: Waypoints, robot: RobotConfig) -> list[PreparedWaypoint]:
    """Snap ground waypoints onto free terrain, lift and free air waypoints (see module docstring);
    the stop of an object goal goes to the approach side of the object (:mod:`.stop`)."""
    if len(waypoints) < 2:
        raise ValidationError(f"a mission needs at least 2 waypoints, but got {len(waypoints)}")
    runs = mode_runs(waypoints.modes)
    seg_of = {i: (s, idx[0], idx[-1]) for s, (_, idx) in enumerate(runs) for i in idx}
    fits_clearance = robot.radius + 0.5 * robot.planner.safety_margin
    fits = world.band.sdf >= fits_clearance
    safe = robot.radius + robot.planner.safety_margin
    radius = robot.landing.search_radius
    out = []
    for i, w in enumerate(waypoints):
        p = np.array(w.position, dtype=np.float64)
        seg, first, last = seg_of[i]
        placed = ""
        if w.mode is Mode.GROUND:
            xy = p[:2]
            # the body must fit at the point itself (interpolated), not only in its cell
            if world.band.query(xy[None])[0][0] < fits_clearance:
                moved = None
                if i == len(waypoints) - 1:
                    moved, placed = _object_stop(world, waypoints, robot, fits_clearance, safe)
                if moved is None:
                    moved = _nearest_cell(
                        world, xy, fits & _on_level(world, xy, p[2] - robot.ride_height, robot), radius
                    )
                if moved is None:
                    _raise_if_only_another_level(world, i, p, fits, robot, (seg, first, last))
                    raise PlanningInfeasibleError(
                        seg,
                        Mode.GROUND,
                        first,
                        last,
                        f"waypoint {i} at {world.show(p)} "
                        f"{explain_ground_cell(world, xy, fits_clearance, robot)}, "
                        f"and no free terrain lies within {radius:g} m",
                    )
                xy = moved
            h, _ = world.terrain.height_at(xy[None])
            q = np.array([xy[0], xy[1], h[0] + robot.ride_height])
            tol = robot.planner.waypoint_height_tolerance
            if tol > 0 and abs(q[2] - p[2]) > tol:
                raise PlanningInfeasibleError(
                    seg, Mode.GROUND, first, last, _height_mismatch(world, i, p, q, robot)
                )
        else:
            q = None
            if i == len(waypoints) - 1:
                q, placed = _object_stop(world, waypoints, robot, fits_clearance, safe)
            if q is None:
                q = free_air_point(world, p, robot, safe, radius)
            if q is None:
                raise PlanningInfeasibleError(
                    seg,
                    Mode.AIR,
                    first,
                    last,
                    f"waypoint {i} at {world.show(p)} is inside an obstacle{_unknown_note(robot)} and no "
                    f"free space lies within {radius:g} m",
                )
        out.append(PreparedWaypoint(i, p, q, w.yaw, w.mode, placed=placed))
    return out


def _raise_if_only_another_level(
    world: PlanningMap,
    i: int,
    p: FloatArray,
    fits: np.ndarray,
    robot: RobotConfig,
    where: tuple[int, int, int],
) -> None:
    """Where free terrain lies within reach but only on another level (:func:`_on_level` kept
    none: a box's top, a ceiling's underside), say so: that tells more than "no free terrain"."""
    radius = robot.landing.search_radius
    other = _nearest_cell(world, p[:2], fits, radius)
    if other is None:
        return
    h, _ = world.terrain.height_at(other[None])
    dz = float(h[0] + robot.ride_height - p[2])
    seg, first, last = where
    why = explain_ground_cell(world, p[:2], robot.radius + 0.5 * robot.planner.safety_margin, robot)
    raise PlanningInfeasibleError(
        seg,
        Mode.GROUND,
        first,
        last,
        f"waypoint {i} at {world.show(p)} {why}; "
        f"the free terrain within {radius:g} m lies on another level, {abs(dz):.2f} m "
        f"{'above' if dz > 0 else 'below'} the waypoint (more than the body's height, "
        f"{robot.body_height:g} m): an object's top, or a ceiling or canopy seen from below",
    )


def _object_stop(
    world: PlanningMap, waypoints: Waypoints, robot: RobotConfig, fits_clearance: float, safe: float
) -> tuple[FloatArray | None, str]:
    """Where the stop (the last waypoint) goes when it is an object goal: the free pose next to
    the object on the approach side (:mod:`.stop`), (x, y) for a ground stop and (x, y, z) for a
    flying one; (None, how) when it is no object goal or that side has no free pose (the caller
    then takes the nearest free place)."""
    w = waypoints[-1]
    p = np.array(w.position, dtype=np.float64)
    if w.mode is Mode.AIR:
        h, _ = world.terrain.height_at(p[None])
        p[2] = max(p[2], h[0] + robot.air.min_flight_height)
    ref = approach_reference(list(waypoints.positions), move_threshold(robot))
    if ref is None or not is_object_goal(world, p, w.mode, robot, p - ref):
        return None, ""
    if w.mode is Mode.GROUND:

        def fits(q: FloatArray) -> bool:  # at the point and in its cell (a landing looks up cells)
            at = world.band.query(q[None, :2])[0][0]
            cell = world.terrain.cell_values(world.band.sdf, q[None])[0]
            return bool(min(at, cell) >= fits_clearance)

    else:

        def fits(q: FloatArray) -> bool:
            h, _ = world.terrain.height_at(q[None])
            high = q[2] >= h[0] + robot.air.min_flight_height
            return bool(high and world.esdf.query(q[None])[0][0] >= safe)

        if fits(p):  # free where it is (lifted to the flight height): nothing to move
            return None, ""
    step = 0.5 * world.terrain.grid.resolution
    q = approach_side_stop(p, ref, fits, robot.landing.search_radius, step)
    if q is None or not next_to_obstacle(world, q, w.mode, robot):
        return None, NEAREST_FREE
    return (q[:2] if w.mode is Mode.GROUND else q), APPROACH_SIDE


def _height_mismatch(world: PlanningMap, i: int, p: FloatArray, q: FloatArray, robot: RobotConfig) -> str:
    """Why a ground waypoint at ``p`` cannot be on the map's ground at ``q`` (its ride height)."""
    head = (
        f"waypoint {i} at {world.show(p)} is {abs(q[2] - p[2]):.2f} m "
        f"{'below' if p[2] < q[2] else 'above'} the map's ground there "
        f"(z = {world.to_world(q)[2] - robot.ride_height:.2f} m"
        f", ride height {robot.ride_height:g} m)"
    )
    if p[2] < q[2]:
        hint = "the surface above it may be a ceiling or canopy seen from below" + (
            "" if len(world.viewpoints) else " (give the sensor's viewpoints so such surfaces are recognised)"
        )
    else:
        hint = "the ground it stands on may be missing from the map (an object's top, or not measured)"
    return (
        f"{head}: {hint}, or the waypoint is wrong (planner.waypoint_height_tolerance = "
        f"{robot.planner.waypoint_height_tolerance:g} m)"
    )


def free_air_point(
    world: PlanningMap, p: FloatArray, robot: RobotConfig, safe: float, radius: float
) -> FloatArray | None:
    """``p`` raised to the minimum flight height, or the nearest voxel centre within ``radius``
    m at least ``safe`` m from obstacles and that high; None when there is none."""
    h, _ = world.terrain.height_at(p[None])
    q = p.copy()
    q[2] = max(q[2], h[0] + robot.air.min_flight_height)
    if world.esdf.query(q[None])[0][0] >= safe:
        return q
    grid = world.esdf.grid
    c = grid.index(q[None])[0]
    r = math.ceil(radius / grid.resolution)
    lo = np.maximum(c - r, 0)
    hi = np.minimum(c + r + 1, np.asarray(grid.shape))
    win = world.esdf.sdf[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] >= safe
    idx = np.argwhere(win) + lo
    if len(idx) == 0:
        return None
    centers = grid.center_of(idx)
    hc, _ = world.terrain.height_at(centers)
    centers = centers[centers[:, 2] >= hc + robot.air.min_flight_height]
    if len(centers) == 0:
        return None
    d = np.linalg.norm(centers - q[None], axis=1)
    best = int(np.argmin(d))
    return centers[best] if d[best] <= radius else None


def ground_components(
    world: PlanningMap, robot: RobotConfig, around: FloatArray | None = None, reach: float = 0.0
) -> NDArray[np.int64]:
    """Per cell, a label of the ground the robot can roll on from there (0: it cannot stand).

    Cells where the body fits (band clearance >= radius + half the safety margin) are joined to
    their 8 neighbours when the terrain heights differ by at most ``ground.max_step``: a ledge,
    a box top or a terrace reached only by a step is another piece of ground. With ``around``
    (x, y) only the square of half-width ``reach`` m about it is labelled (0 elsewhere): ground
    is "the same" for a landing when it connects nearby, not through a far detour.
    """
    t = world.terrain
    fits = world.band.sdf >= robot.radius + 0.5 * robot.planner.safety_margin
    window = (slice(None), slice(None))
    if around is not None:
        grid = t.grid
        c = grid.index(np.asarray(around, dtype=np.float64)[None, :2])[0]
        k = math.ceil(reach / grid.resolution)
        window = tuple(slice(max(int(c[a]) - k, 0), min(int(c[a]) + k + 1, grid.shape[a])) for a in range(2))
    f, h = fits[window], t.height[window]
    nx, ny = f.shape
    flat = np.arange(nx * ny).reshape(nx, ny)
    src, dst = [], []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = (slice(0, nx - dx), slice(max(0, -dy), ny - max(0, dy)))
        b = (slice(dx, nx), slice(max(0, dy), ny - max(0, -dy)))
        join = f[a] & f[b] & (np.abs(h[a] - h[b]) <= robot.ground.max_step)
        src.append(flat[a][join])
        dst.append(flat[b][join])
    i, j = np.concatenate(src), np.concatenate(dst)
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(nx * ny, nx * ny))
    _, label = connected_components(graph, directed=False)
    label = label.reshape(nx, ny).astype(np.int64) + 1
    label[~f] = 0
    if around is None:
        return label
    out = np.zeros(fits.shape, dtype=np.int64)
    out[window] = label
    return out


def _landing_cell(
    world: PlanningMap, target: FloatArray, robot: RobotConfig, piece_args: tuple
) -> FloatArray:
    """Touchdown point (3,) at the ride height over the nearest good landing cell near ``target``
    (the next ground waypoint) that lies on ground connected to the target's within twice the
    landing search radius (see :func:`ground_components`): never on a ledge, box or roof beside it."""
    t = world.terrain
    components = ground_components(world, robot, target[:2], 2.0 * robot.landing.search_radius)
    ok = (
        (world.band.sdf >= robot.radius + robot.planner.safety_margin)
        & (t.slope <= math.radians(robot.landing.max_slope_deg))
        & (t.roughness <= robot.ground.max_roughness)
        & t.known
    )
    seg, first, last = piece_args
    label = int(t.cell_values(components, target[None, :2])[0])
    radius = robot.landing.search_radius
    xy = _nearest_cell(world, target[:2], ok & (components == label), radius) if label else None
    if xy is None:
        elsewhere = _nearest_cell(world, target[:2], ok, radius) is not None
        why = f"no landing cell (flat, free, known) within {radius:g} m of {world.show(target[:2])} " + (
            "on ground connected to it: the flat free cells nearby are on another level "
            f"(a step of more than {robot.ground.max_step:g} m away: a ledge, box or roof)"
            if elsewhere
            else "(the ground there is unknown, too steep or too close to obstacles)"
        )
        raise PlanningInfeasibleError(seg, Mode.AIR, first, last, why)
    if t.cell_values(ok, target[None, :2])[0] and np.linalg.norm(xy - target[:2]) < t.grid.resolution:
        xy = target[:2]
    h, _ = t.height_at(xy[None])
    return np.array([xy[0], xy[1], h[0] + robot.ride_height])


def _vertical_free(world: PlanningMap, bottom: FloatArray, top: FloatArray, robot: RobotConfig) -> bool:
    check = air_checker(world, robot.radius, -np.inf)
    return straight_leg_free(bottom, top, check, 0.5 * world.esdf.grid.resolution)


def layout_pieces(world: PlanningMap, prepared: list[PreparedWaypoint], robot: RobotConfig) -> list[Piece]:
    """Split the mission into ground, take-off, air and landing pieces (see module docstring)."""
    runs = mode_runs(tuple(w.mode for w in prepared))
    pieces: list[Piece] = []
    current: FloatArray | None = None

    def make(kind: PieceKind, seg: int, idx: list[int], start, end, refs: list[int]) -> Piece:
        ref = np.array([prepared[i].position for i in refs]).reshape(-1, 3)
        yaws = np.array([np.nan if prepared[i].yaw is None else prepared[i].yaw for i in refs])
        first, last = prepared[idx[0]].index, prepared[idx[-1]].index
        return Piece(kind, seg, first, last, start, end, ref, tuple(prepared[i].index for i in refs), yaws)

    for s, (mode, idx) in enumerate(runs):
        if mode is Mode.GROUND:
            if current is None:
                start, refs = prepared[idx[0]].position, idx[1:-1]
            else:
                start = current
                near = np.linalg.norm(prepared[idx[0]].position - current) < 1e-2
                refs = idx[1:-1] if near else idx[:-1]
            end = prepared[idx[-1]].position if (current is None or len(idx) > 1) else start
            piece = make(PieceKind.GROUND, s, idx, start, end, list(refs))
            if s == len(runs) - 1 and prepared[idx[-1]].yaw is not None:  # face it at the end
                piece = dataclasses.replace(piece, end_yaw=float(prepared[idx[-1]].yaw))  # type: ignore[arg-type]
            pieces.append(piece)
            current = end
            continue
        if current is not None:
            liftoff = current
            h, _ = world.terrain.height_at(liftoff[None])
            top = np.array([liftoff[0], liftoff[1], h[0] + robot.takeoff_height])
            piece = make(PieceKind.TAKEOFF, s, idx, liftoff, top, [])
            if not _vertical_free(world, liftoff, top, robot):
                raise piece.blocked(
                    f"the take-off column above {world.show(liftoff)} is not free{_unknown_note(robot)}"
                )
            pieces.append(piece)
            start, refs = top, list(idx)
        else:
            start, refs = prepared[idx[0]].position, list(idx[1:])
        if s + 1 < len(runs):
            nxt = prepared[runs[s + 1][1][0]]
            args = (s, prepared[idx[0]].index, prepared[idx[-1]].index)
            touchdown = _landing_cell(world, nxt.position, robot, args)
            h, _ = world.terrain.height_at(touchdown[None])
            approach = np.array([touchdown[0], touchdown[1], h[0] + robot.takeoff_height])
            land = make(PieceKind.LAND, s, idx, approach, touchdown, [])
            if not _vertical_free(world, touchdown, approach, robot):
                raise land.blocked(
                    f"the landing column above {world.show(touchdown)} is not free{_unknown_note(robot)}"
                )
            pieces.append(make(PieceKind.AIR, s, idx, start, approach, refs))
            pieces.append(land)
            current = touchdown
        else:
            end = prepared[idx[-1]].position
            inner = refs[:-1] if refs and refs[-1] == idx[-1] else refs
            last = make(PieceKind.AIR, s, idx, start, end, inner)
            yaw_end = prepared[idx[-1]].yaw
            pieces.append(dataclasses.replace(last, end_yaw=np.nan if yaw_end is None else float(yaw_end)))
            current = end
    return pieces


def _unknown_note(robot: RobotConfig) -> str:
    if robot.planner.unknown == "occupied":
        return " (planner.unknown = 'occupied': no sensor ray observed it empty)"
    return ""


def ground_leg(world: PlanningMap, a: FloatArray, b: FloatArray, robot: RobotConfig) -> FloatArray | None:
    """Collision-free rolling polyline (K, 3) from ``a`` to ``b`` (both included) at ride height,
    or None when no ground path exists: the straight leg where the body fits along it, else a
    searched path (at radius + safety margin, or at the bare radius through a tight passage)."""
    opts = robot.planner
    body = body_clearance(robot, Mode.GROUND)  # the radius and the tracking bound
    check = ground_checker(world, max(robot.radius + 0.5 * opts.safety_margin, body))
    if np.linalg.norm(b - a) < 1e-9 or straight_leg_free(a, b, check, 0.5 * world.terrain.grid.resolution):
        return np.vstack([a, b])
    xy = ground_path(world, a, b, safe_clearance(robot, Mode.GROUND))
    if xy is None:
        xy = ground_path(world, a, b, body)
    if xy is None:
        return None
    h, _ = world.terrain.height_at(xy)
    poly = np.column_stack([xy, h + robot.ride_height])
    poly[0], poly[-1] = a, b
    return poly


def guide_path(world: PlanningMap, piece: Piece, robot: RobotConfig) -> tuple[FloatArray, FloatArray]:
    """Collision-free polyline (K, 3) start → references → end, and the references' arc lengths (R,).

    Straight legs are kept where free; a colliding leg is replaced by a searched path.
    """
    vertices = np.vstack([piece.start[None], piece.references, piece.end[None]])
    ground = piece.kind is PieceKind.GROUND
    opts = robot.planner
    body = body_clearance(robot, Mode.AIR)  # the radius and the tracking bound
    clearance = max(robot.radius + 0.5 * opts.safety_margin, body)
    min_h = robot.air.min_flight_height - opts.air_search_resolution
    check = air_checker(world, clearance, min(min_h, robot.takeoff_height - opts.air_search_resolution))
    step = 0.5 * world.terrain.grid.resolution
    parts = [vertices[:1]]
    ref_vertex = []
    for k in range(len(vertices) - 1):
        a, b = vertices[k], vertices[k + 1]
        if ground:
            poly = ground_leg(world, a, b, robot)
            if poly is None:
                raise piece.blocked(explain_ground_block(world, a, b, robot.radius, robot))
            leg = poly[1:]
        elif np.linalg.norm(b - a) < 1e-9 or straight_leg_free(a, b, check, step):
            leg = b[None]
        else:
            min_h = min(robot.air.min_flight_height, robot.takeoff_height)
            path = air_path(world, a, b, safe_clearance(robot, Mode.AIR), min_h, opts.air_search_resolution)
            if path is None:  # only a tight passage: plan it at the bare radius (and tracking bound)
                path = air_path(world, a, b, body, min_h, opts.air_search_resolution)
            if path is None:
                raise piece.blocked(
                    explain_air_block(world, a, b, robot.radius, min_h, opts.air_search_resolution)
                )
            leg = path[1:]
        parts.append(leg)
        ref_vertex.append(sum(len(p) for p in parts) - 1)
    poly = np.vstack(parts)
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    ref_arc = arc[np.array(ref_vertex[:-1], dtype=np.int64)] if len(ref_vertex) > 1 else np.zeros(0)
    return poly, ref_arc
