"""The planner's map, built once from a measured cloud and reused for every plan on it.

Steps of :func:`build_map`: 1. shift to a local origin (the first waypoint; see
:func:`_local_origin`); 2. keep the cloud within ``planner.corridor`` of the mission's legs
and check the grid's size before allocating it; 3. what the sensor saw: surfaces seen from
below and free space along its rays (:mod:`.visibility`, when the viewpoints are known);
4. ground and obstacles, the start's footprint as ground, the calibrated imagination where the
measurement has no ground (:mod:`.terrain`); 5. occupancy (overhead shadows, imagined obstacles
with their margin, unknown space by ``planner.unknown``), the 3-D distance field and the ground
band field (:mod:`.esdf`).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.esdf import (
    BandField,
    DistanceField,
    build_band_field,
    build_distance_field,
    obstacle_occupancy,
    truncated_squared_edt,
)
from tadreamer.planning.grid import Grid
from tadreamer.planning.terrain import SOURCE_IMAGINED, TerrainMap, build_terrain, classify_ground
from tadreamer.planning.visibility import carve_free, overhead_shadow, point_origins, seen_from_below
from tadreamer.types import PointCloud

__all__ = ["MapSelection", "MapTooLargeError", "PlanningMap", "build_map", "build_selected", "select_map"]

#: Without waypoints, coordinates larger than this (m) are mapped relative to a rounded local
#: origin (UTM eastings, northings).
LOCAL_ORIGIN_ABOVE_M = 1.0e4
#: Measured ground this far (m) beyond the start's footprint must agree with the start's height.
FOOTPRINT_CHECK_M = 1.0
#: The 2-D terrain layers cost about as much memory per cell as this many voxels.
CELL_VOXELS = 50
#: Largest ball radius (voxels) :func:`dilate_ball` grows through the truncated EDT (its uint16 range).
MAX_EDT_DILATION = 120


class MapTooLargeError(ValidationError):
    """The map the mission needs would not fit in ``planner.max_voxels``; nothing was allocated."""


@dataclass(frozen=True, eq=False)
class PlanningMap:
    """Terrain, 3-D signed distance field and ground band field over one box.

    The grids and every array here are in the map's local frame: ``world = local + offset``
    (``offset`` (3,) m is the first waypoint; see :func:`_local_origin`). ``plan``
    takes and returns ``world`` coordinates and does the shift itself.

    ``ground_points`` and ``obstacle_points`` (M, 3, local) are the measured points split by the
    terrain filter (``ground_mask`` (N,) marks the ground points of the input cloud; points
    outside the mission's corridor are in neither); ``overhead_points`` those seen from below
    (obstacles). ``seen_free`` (nx, ny, nz) marks voxels a sensor ray crossed (None without
    viewpoints: nothing is known to be free); ``observed_ground`` (nx, ny) cells within one
    plane-fit σ of measured ground (or the start's footprint); ``terrain.source`` says which
    cells are known only from the imagined cloud. ``timing`` holds seconds per build step.
    ``robot`` is the config the map was built for (radius, ride height, ground limits and the
    unknown-space policy shape it).
    """

    terrain: TerrainMap
    esdf: DistanceField
    band: BandField
    ground_points: FloatArray
    obstacle_points: FloatArray
    robot: RobotConfig
    timing: dict[str, float] = field(default_factory=dict)
    ground_mask: np.ndarray | None = None
    offset: FloatArray = field(default_factory=lambda: np.zeros(3))
    seen_free: NDArray[np.bool_] | None = None
    observed_ground: NDArray[np.bool_] | None = None
    overhead_points: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    viewpoints: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    has_imagined: bool = False

    @property
    def lower(self) -> FloatArray:
        return np.asarray(self.esdf.grid.origin)

    @property
    def upper(self) -> FloatArray:
        return self.esdf.grid.upper

    def contains_xy(self, points: FloatArray) -> np.ndarray:
        """Whether (N, ≥2) local points lie over the map."""
        return self.terrain.grid.contains(points[:, :2])

    def to_local(self, points: ArrayLike) -> FloatArray:
        p = np.asarray(points, dtype=np.float64)
        return p - self.offset[: p.shape[-1]]

    def to_world(self, points: ArrayLike) -> FloatArray:
        p = np.asarray(points, dtype=np.float64)
        return p + self.offset[: p.shape[-1]]

    def show(self, point: ArrayLike) -> str:
        """A local point as the user knows it: "(x, y[, z])" in ``world``, 2 decimals."""
        return "(" + ", ".join(f"{v:.2f}" for v in self.to_world(point)) + ")"

    def imagined_cells(self, points: FloatArray) -> NDArray[np.bool_]:
        """Whether (N, ≥2) local points lie over terrain known only from the imagined cloud."""
        src = self.terrain.source
        if src is None or not self.has_imagined:
            return np.zeros(len(points), dtype=bool)
        return self.terrain.cell_values(src, points) == SOURCE_IMAGINED

    def unobserved(self, points: FloatArray, ground: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Whether (N, 3) local points lie in unobserved space: a flying point in a voxel no
        sensor ray crossed, a rolling one over ground not measured near it."""
        out = np.ones(len(points), dtype=bool)
        if self.observed_ground is not None and ground.any():
            out[ground] = ~self.terrain.cell_values(self.observed_ground, points[ground])
        air = ~ground
        if self.seen_free is not None and air.any():
            idx = self.esdf.grid.index(points[air])
            out[air] = ~self.seen_free[idx[:, 0], idx[:, 1], idx[:, 2]]
        return out


@dataclass(frozen=True, eq=False)
class MapSelection:
    """What of its inputs a map is built from (steps 1 and 2 of :func:`build_map`): the local
    ``offset`` (3,), the cloud's points within the mission's corridor (``keep`` (N,)), the
    imagined cloud's (``imagined_keep`` (M,), None without one) and the box ``lo``..``hi`` (3,
    local, margins included). The waypoints enter a map through these alone, so two missions
    with the same selection (on the same cloud, viewpoints, start and imagined cloud) have the
    same map: a shorter route whose corridor holds the same points (:meth:`same`)."""

    offset: FloatArray
    keep: NDArray[np.bool_]
    imagined_keep: NDArray[np.bool_] | None
    lo: FloatArray
    hi: FloatArray

    def same(self, other: MapSelection) -> bool:
        """Whether ``other`` selects exactly what this does (so builds the same map)."""
        im_a, im_b = self.imagined_keep, other.imagined_keep
        return (
            np.array_equal(self.offset, other.offset)
            and np.array_equal(self.lo, other.lo)
            and np.array_equal(self.hi, other.hi)
            and np.array_equal(self.keep, other.keep)
            and (im_a is None) == (im_b is None)
            and (im_a is None or im_b is None or np.array_equal(im_a, im_b))
        )


def build_map(
    cloud: PointCloud,
    robot: RobotConfig | None = None,
    include: ArrayLike | None = None,
    *,
    viewpoints: ArrayLike | None = None,
    start: ArrayLike | None = None,
    imagined: PointCloud | None = None,
) -> PlanningMap:
    """Build the planning map from a ``world`` cloud (see the module docstring for the steps).

    ``include`` (K, 3), in mission order (the waypoints): points that must lie inside the map;
    the cloud is used within ``planner.corridor`` of the legs between them (all of it without
    ``include``). The map spans that plus ``planner.margin`` on each side, and vertically up to
    the highest point plus the take-off height and the margin. ``viewpoints`` (K, 3) are the
    sensor origins in ``world`` (with several, the cloud's integer ``viewpoint`` attribute says
    which measured each point); without them no space is known to be free and surfaces seen
    from below are not recognised. ``start`` (3,) is where the robot stands at the start (body
    centre): its footprint is ground by definition, even where the sensor does not see it.
    ``imagined`` is the calibrated imagined cloud in ``world``: its ground is used where the
    measured cloud has none, its obstacles where no ray saw free space, with
    ``planner.imagined_margin`` more clearance. Raises :class:`MapTooLargeError` before any
    large allocation when the grid would exceed ``planner.max_voxels``.
    """
    robot = robot or RobotConfig()
    selection = select_map(cloud, robot, include, viewpoints=viewpoints, imagined=imagined)
    return build_selected(selection, cloud, robot, viewpoints=viewpoints, start=start, imagined=imagined)


def select_map(
    cloud: PointCloud,
    robot: RobotConfig,
    include: ArrayLike | None = None,
    *,
    viewpoints: ArrayLike | None = None,
    imagined: PointCloud | None = None,
) -> MapSelection:
    """Steps 1 and 2 of :func:`build_map` (its arguments): the inputs checked, the local origin,
    the corridor and the grid's box, its size checked before anything large is allocated."""
    opts = robot.planner
    for name, c in (("the planner's map", cloud), ("the imagined cloud", imagined)):
        if c is not None and c.frame is not Frame.WORLD:
            raise ValidationError(f"{name} must be in the 'world' frame, but it is in '{c.frame.value}'")
    if len(cloud) == 0:
        raise ValidationError("the map cloud has no points")
    if opts.unknown == "occupied" and viewpoints is None:
        raise ValidationError(
            "planner.unknown = 'occupied' needs the sensor viewpoints (no space is known to be free "
            "without them): pass viewpoints, or use planner.unknown = 'free'"
        )
    extra_w = np.zeros((0, 3)) if include is None else np.asarray(include, dtype=np.float64).reshape(-1, 3)
    # 1. the local origin: every later number is relative to it (see _local_origin)
    offset = _local_origin(cloud.points, extra_w)
    points = cloud.points - offset if np.any(offset) else cloud.points
    extra = extra_w - offset
    # 2. the corridor and the grid's size, before anything large is allocated
    keep = _corridor(points, extra, opts.corridor, opts.resolution)
    pts = points[keep]
    if len(pts) == 0:
        raise ValidationError(
            f"no map point lies within planner.corridor = {opts.corridor:g} m of the mission"
        )
    im_pts = np.zeros((0, 3))
    im_keep = None
    if imagined is not None and len(imagined):
        im_local = imagined.points - offset
        im_keep = _corridor(im_local, extra, opts.corridor, opts.resolution)
        im_pts = im_local[im_keep]
    allp = np.concatenate([pts, im_pts, extra])
    lo = allp.min(axis=0) - opts.margin
    hi = allp.max(axis=0) + opts.margin
    hi[2] += robot.takeoff_height + robot.radius
    lo[2] -= robot.radius
    _check_size(lo, hi, robot, points, extra)
    return MapSelection(offset, keep, im_keep, lo, hi)


def build_selected(
    selection: MapSelection,
    cloud: PointCloud,
    robot: RobotConfig,
    *,
    viewpoints: ArrayLike | None = None,
    start: ArrayLike | None = None,
    imagined: PointCloud | None = None,
) -> PlanningMap:
    """Steps 3 to 5 of :func:`build_map` on what :func:`select_map` selected (the same
    ``cloud``, ``viewpoints`` and ``imagined``): the map itself."""
    opts = robot.planner
    t0 = time.perf_counter()
    offset, keep, lo, hi = selection.offset, selection.keep, selection.lo, selection.hi
    points = cloud.points - offset if np.any(offset) else cloud.points
    pts = points[keep]
    im_pts = np.zeros((0, 3))
    if imagined is not None and selection.imagined_keep is not None:
        im_pts = (imagined.points - offset)[selection.imagined_keep]
    res = opts.resolution
    grid2 = Grid.covering(lo[:2], hi[:2], res)
    grid3 = Grid(
        (grid2.origin[0], grid2.origin[1], float(lo[2])),
        res,
        (*grid2.shape, Grid.covering([lo[2]], [hi[2]], res).shape[0]),
    )
    # 3. what the sensor saw
    origins = None
    vp_local = np.zeros((0, 3))
    below = np.zeros(len(pts), dtype=bool)
    steep = np.zeros(len(pts), dtype=bool)
    if viewpoints is not None:
        vp_local = np.asarray(viewpoints, dtype=np.float64).reshape(-1, 3) - offset
        index = cloud.attributes.get("viewpoint")
        origin_id = point_origins(len(cloud), vp_local, None if index is None else np.asarray(index))[keep]
        origins = vp_local[origin_id]
        below, steep = seen_from_below(pts, origins, res, steep_deg=opts.terrain.filter_slope_deg)
    t1 = time.perf_counter()
    # 4. ground and terrain
    is_ground = np.zeros(len(pts), dtype=bool)
    maybe = ~below & ~steep
    is_ground[maybe] = classify_ground(pts[maybe], grid2, robot)
    ground = pts[is_ground]
    start_local = None if start is None else np.asarray(start, dtype=np.float64).reshape(3) - offset
    footprint = _footprint(grid2, ground, start_local, robot, float(offset[2]))
    fill, im_obstacles = None, np.zeros((0, 3))
    if len(im_pts):
        im_ground = classify_ground(im_pts, grid2, robot)
        fill, im_obstacles = im_pts[im_ground], im_pts[~im_ground]
    measured_ground = np.concatenate([ground, footprint])
    terrain, _ = build_terrain(
        measured_ground,
        grid2,
        robot,
        is_ground=np.ones(len(measured_ground), dtype=bool),
        fill=fill,
        fill_confidence=opts.imagined_confidence,
    )
    t2 = time.perf_counter()
    # 5. occupancy, distance fields
    seen_free = None
    if origins is not None:
        seen_free = carve_free(grid3, pts, vp_local, origin_id, 1.5 * res)
        if start_local is not None:
            _carve_body(seen_free, grid3, start_local, robot)
    obstacles = pts[~is_ground]
    occ = obstacle_occupancy(grid3, obstacles, terrain, robot)
    if len(im_obstacles):
        occ |= _imagined_occupancy(grid3, im_obstacles, terrain, robot, seen_free)
    occ |= overhead_shadow(grid3, pts[below], seen_free)
    t3 = time.perf_counter()
    band = build_band_field(terrain, grid3, occ, robot)
    t4 = time.perf_counter()
    if opts.unknown == "occupied" and seen_free is not None:
        occ |= ~seen_free
    esdf = build_distance_field(grid3, occ, opts.esdf_max_distance)
    t5 = time.perf_counter()
    ground_mask = np.zeros(len(cloud), dtype=bool)
    ground_mask[np.flatnonzero(keep)[is_ground]] = True
    observed = _near(terrain.observed, _fit_sigma_cells(grid2, robot))
    timing = {
        "visibility_s": t1 - t0,
        "terrain_s": t2 - t1,
        "occupancy_s": t3 - t2,
        "band_s": t4 - t3,
        "esdf_s": t5 - t4,
        "total_s": t5 - t0,
    }
    return PlanningMap(
        terrain,
        esdf,
        band,
        ground,
        obstacles,
        robot,
        timing,
        ground_mask,
        offset,
        seen_free,
        observed,
        pts[below],
        vp_local,
        bool(fill is not None and len(fill)),
    )


def _corridor(points: FloatArray, legs: FloatArray, corridor: float, res: float) -> NDArray[np.bool_]:
    """Points (N,) within about ``corridor`` m (in x, y) of the polyline through ``legs`` (K, 3),
    on a raster of corridor/8 cells (never less: a point is kept when its raster cell is)."""
    if len(legs) == 0:
        return np.ones(len(points), dtype=bool)
    cell = max(corridor / 8.0, res)
    lo = legs[:, :2].min(axis=0) - corridor - cell
    hi = legs[:, :2].max(axis=0) + corridor + cell
    raster = Grid.covering(lo, hi, cell)
    if np.prod(raster.shape) > 4e7:  # legs thousands of corridors long: the size check reports it
        return np.ones(len(points), dtype=bool)
    on_leg = np.zeros(raster.shape, dtype=bool)
    ends = legs[:, :2] if len(legs) > 1 else np.repeat(legs[:1, :2], 2, axis=0)
    for a, b in itertools.pairwise(ends):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.5 * cell))) + 1)
        q = a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None]
        idx = raster.index(q)
        on_leg[idx[:, 0], idx[:, 1]] = True
    near = ndimage.distance_transform_edt(~on_leg) * cell <= corridor + cell
    inside = raster.contains(points[:, :2])
    out = np.zeros(len(points), dtype=bool)
    idx = raster.index(points[inside])
    out[np.flatnonzero(inside)] = near[idx[:, 0], idx[:, 1]]
    return out


def _check_size(
    lo: FloatArray, hi: FloatArray, robot: RobotConfig, cloud: FloatArray, extra: FloatArray
) -> None:
    """Raise :class:`MapTooLargeError` (naming the size, the limit and the options) before the
    grid over [lo, hi] is allocated."""
    opts = robot.planner
    res = opts.resolution
    n = np.maximum(np.ceil((hi - lo) / res - 1e-9), 1)
    voxels = float(np.prod(n))
    cells = float(n[0] * n[1])
    limit = float(opts.max_voxels)
    if voxels <= limit and cells * CELL_VOXELS <= limit:
        return
    span = hi - lo
    what = (
        f"{int(n[0])} × {int(n[1])} × {int(n[2])} = {voxels / 1e6:,.0f} M voxels"
        if voxels > limit
        else f"{int(n[0])} × {int(n[1])} terrain cells (each as costly as {CELL_VOXELS} voxels)"
    )
    fit = res * (max(voxels / limit, cells * CELL_VOXELS / limit)) ** (1 / 3)
    why = f"it spans {span[0]:,.0f} × {span[1]:,.0f} × {span[2]:,.0f} m"
    if len(extra):
        clo, chi = cloud.min(axis=0), cloud.max(axis=0)
        gap = np.linalg.norm(np.maximum(np.maximum(clo - extra, extra - chi), 0.0)[:, :2], axis=1)
        k = int(np.argmax(gap))
        if gap[k] > opts.corridor:
            why += f"; waypoint {k} lies {gap[k]:,.0f} m outside the cloud"
    raise MapTooLargeError(
        f"the map would need {what} at planner.resolution = {res:g} m, more than planner.max_voxels = "
        f"{limit / 1e6:,.0f} M (about {8 * limit / 2**30:.1f} GiB); {why}. Raise planner.resolution "
        f"(to about {fit:.2g} m), narrow planner.corridor ({opts.corridor:g} m) or raise planner.max_voxels"
    )


def _local_origin(points: FloatArray, include: FloatArray) -> FloatArray:
    """The map's local origin (3,) m in the input frame: the first mission point when there is
    one, else zero or (per axis whose coordinates exceed ``LOCAL_ORIGIN_ABOVE_M``, e.g. UTM) the
    cloud's box centre rounded to 100 m.

    Anchoring at the first waypoint makes the plan independent of the frame it is given in, to
    the last bit: for coordinates of one region, ``x - w`` is exact (Sterbenz), so the same
    mission in UTM or recentred on any of its own points gives identical local numbers, and the
    optimiser (whose line search amplifies last-bit differences into centimetres) takes the
    same path. Small coordinates anchored this way keep their precision as well.
    """
    if len(include):
        return include[0].copy()
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    big = np.maximum(np.abs(lo), np.abs(hi)) > LOCAL_ORIGIN_ABOVE_M
    return np.where(big, np.round(centre / 100.0) * 100.0, 0.0)


def _fit_sigma_cells(grid: Grid, robot: RobotConfig) -> int:
    opts = robot.planner.terrain
    footprint = opts.fit_radius if opts.fit_radius > 0 else robot.radius
    return max(1, math.ceil(0.5 * footprint / grid.resolution))


def _near(mask: NDArray[np.bool_], cells: int) -> NDArray[np.bool_]:
    """Cells within ``cells`` of a True cell (Euclidean)."""
    if not mask.any():
        return mask.copy()
    return ndimage.distance_transform_edt(~mask) <= cells


def _footprint(
    grid: Grid, ground: FloatArray, start: FloatArray | None, robot: RobotConfig, offset_z: float = 0.0
) -> FloatArray:
    """Ground points (M, 3) for the cells of the start's footprint that hold no measured
    ground: 2 × 2 per cell at the height the robot stands on (start z − ride height). The
    footprint is the body's radius plus the planner's safety margin and a cell, so the start
    meets the clearance the planner asks of every other place.
    A start far above or below the measured ground around it is an error (``offset_z`` only
    shifts the heights in that message back to ``world``)."""
    if start is None:
        return np.zeros((0, 3))
    res = grid.resolution
    r = robot.radius + robot.planner.safety_margin + res
    k = math.ceil(r / res)
    c = grid.index(start[None, :2])[0]
    ii, jj = np.meshgrid(np.arange(c[0] - k, c[0] + k + 1), np.arange(c[1] - k, c[1] + k + 1), indexing="ij")
    cells = np.stack([ii.ravel(), jj.ravel()], axis=1)
    cells = cells[np.all((cells >= 0) & (cells < np.asarray(grid.shape)), axis=1)]
    centers = grid.center_of(cells)
    cells = cells[np.linalg.norm(centers - start[None, :2], axis=1) <= r]
    seen = np.zeros(grid.shape, dtype=bool)
    if len(ground):
        gi = grid.index(ground)
        seen[gi[:, 0], gi[:, 1]] = True
    cells = cells[~seen[cells[:, 0], cells[:, 1]]]
    if len(cells) == 0:
        return np.zeros((0, 3))
    tol = robot.planner.waypoint_height_tolerance
    around = r + FOOTPRINT_CHECK_M
    near = (
        ground[np.linalg.norm(ground[:, :2] - start[None, :2], axis=1) <= around] if len(ground) else ground
    )
    stand = start[2] - robot.ride_height
    if tol > 0 and len(near) and abs(float(np.median(near[:, 2])) - stand) > tol:
        h = float(np.median(near[:, 2]))
        raise ValidationError(
            f"the start (the first waypoint, body centre at z = {start[2] + offset_z:.2f} m) is "
            f"{abs(h - stand):.2f} m {'below' if stand < h else 'above'} the measured ground around it "
            f"(z = {h + offset_z:.2f} m, ride height {robot.ride_height:g} m): its footprint cannot be "
            f"ground there; check the waypoint's z (planner.waypoint_height_tolerance = {tol:g} m)"
        )
    sub = np.array([[-0.25, -0.25], [-0.25, 0.25], [0.25, -0.25], [0.25, 0.25]]) * res
    xy = (grid.center_of(cells)[:, None, :] + sub[None]).reshape(-1, 2)
    return np.column_stack([xy, np.full(len(xy), start[2] - robot.ride_height)])


def _carve_body(seen_free: NDArray[np.bool_], grid: Grid, start: FloatArray, robot: RobotConfig) -> None:
    """The robot's own body volume at the start is free (it stands there)."""
    r = robot.radius
    lo = grid.index((start - r)[None])[0]
    hi = grid.index((start + r)[None])[0] + 1
    box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
    centers = [grid.centers(a)[s] for a, s in enumerate(box)]
    X, Y, Z = np.meshgrid(*centers, indexing="ij")
    inside = (X - start[0]) ** 2 + (Y - start[1]) ** 2 + (Z - start[2]) ** 2 <= r * r
    seen_free[box] |= inside


def _imagined_occupancy(
    grid: Grid,
    obstacles: FloatArray,
    terrain: TerrainMap,
    robot: RobotConfig,
    seen_free: NDArray[np.bool_] | None,
) -> NDArray[np.bool_]:
    """Voxels the imagined obstacles occupy, grown by ``planner.imagined_margin``, except where
    a sensor ray saw free space (the measurement wins)."""
    occ = obstacle_occupancy(grid, obstacles, terrain, robot)
    k = math.ceil(robot.planner.imagined_margin / grid.resolution - 1e-9)
    if k > 0 and occ.any():
        occ = dilate_ball(occ, k)
    if seen_free is not None:
        occ &= ~seen_free
    return occ


def dilate_ball(mask: NDArray[np.bool_], k: int) -> NDArray[np.bool_]:
    """``mask`` (nx, ny, nz) grown by a ball of ``k`` voxels: the voxels whose centre lies within
    ``k`` voxel edges of a True one's (``ndimage.binary_dilation`` with that ball, outside False).

    The squared distances are integers, exact in the truncated EDT (:func:`truncated_squared_edt`
    is exact up to its truncation), so the threshold gives the dilation's voxels exactly, at the
    cost of a few shifted minima per tile instead of one pass per ball offset (a 3-voxel ball has
    123 of them)."""
    if k > MAX_EDT_DILATION:  # beyond the EDT's uint16 range: the plain dilation
        r = np.arange(-k, k + 1)
        ball = (r[:, None, None] ** 2 + r[None, :, None] ** 2 + r[None, None, :] ** 2) <= k * k
        return ndimage.binary_dilation(mask, structure=ball)
    return truncated_squared_edt(mask, k) <= k * k
