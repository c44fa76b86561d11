"""The planner's map, built once from a measured cloud and reused for every plan on it."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.esdf import (
    BandField,
    DistanceField,
    build_band_field,
    build_distance_field,
    obstacle_occupancy,
)
from tadreamer.planning.grid import Grid
from tadreamer.planning.terrain import TerrainMap, build_terrain
from tadreamer.types import PointCloud

__all__ = ["PlanningMap", "build_map"]


@dataclass(frozen=True, eq=False)
class PlanningMap:
    """Terrain, 3-D signed distance field and ground band field over one ``world`` box.

    ``ground_points`` and ``obstacle_points`` (M, 3) are the measured points split by the terrain
    filter (``ground_mask`` (N,) marks the ground points of the input cloud); ``timing`` holds
    seconds per build step. ``robot`` is the config the map was built
    for (radius, ride height and ground limits shape the band field and traversability).
    """

    terrain: TerrainMap
    esdf: DistanceField
    band: BandField
    ground_points: FloatArray
    obstacle_points: FloatArray
    robot: RobotConfig
    timing: dict[str, float] = field(default_factory=dict)
    ground_mask: np.ndarray | None = None

    @property
    def lower(self) -> FloatArray:
        return np.asarray(self.esdf.grid.origin)

    @property
    def upper(self) -> FloatArray:
        return self.esdf.grid.upper

    def contains_xy(self, points: FloatArray) -> np.ndarray:
        return self.terrain.grid.contains(points[:, :2])


def build_map(
    cloud: PointCloud,
    robot: RobotConfig | None = None,
    include: ArrayLike | None = None,
) -> PlanningMap:
    """Build the planning map from a ``world`` cloud; ``include`` (K, 3) points must lie inside it.

    The map covers the cloud and ``include`` (e.g. the waypoints) plus ``planner.margin`` on each
    side, and vertically up to the highest of them plus the take-off height and the margin.
    """
    robot = robot or RobotConfig()
    if cloud.frame is not Frame.WORLD:
        raise ValidationError(
            f"the planner's map must be in the 'world' frame, but the cloud is in '{cloud.frame.value}'"
        )
    if len(cloud) == 0:
        raise ValidationError("the map cloud has no points")
    opts = robot.planner
    t0 = time.perf_counter()
    pts = cloud.points
    extra = np.zeros((0, 3)) if include is None else np.asarray(include, dtype=np.float64).reshape(-1, 3)
    allp = np.concatenate([pts, extra]) if len(extra) else pts
    lo = allp.min(axis=0) - opts.margin
    hi = allp.max(axis=0) + opts.margin
    hi[2] += robot.takeoff_height + robot.radius
    lo[2] -= robot.radius
    res = opts.resolution
    grid2 = Grid.covering(lo[:2], hi[:2], res)
    terrain, is_ground = build_terrain(pts, grid2, robot)
    t1 = time.perf_counter()
    obstacles = pts[~is_ground]
    grid3 = Grid(
        (grid2.origin[0], grid2.origin[1], float(lo[2])),
        res,
        (*grid2.shape, Grid.covering([lo[2]], [hi[2]], res).shape[0]),
    )
    occ = obstacle_occupancy(grid3, obstacles, terrain, robot)
    esdf = build_distance_field(grid3, occ, opts.esdf_max_distance)
    t2 = time.perf_counter()
    band = build_band_field(terrain, grid3, occ, robot)
    t3 = time.perf_counter()
    timing = {"terrain_s": t1 - t0, "esdf_s": t2 - t1, "band_s": t3 - t2, "total_s": t3 - t0}
    return PlanningMap(terrain, esdf, band, pts[is_ground], obstacles, robot, timing, is_ground)
