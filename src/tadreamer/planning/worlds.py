"""Seeded synthetic worlds with known geometry, for planner tests and benchmarks.

A box world is a floor (optionally undulating) with axis-aligned boxes standing on it and
optionally a full-width wall that no ground path can pass. Its cloud samples the visible
surfaces (floor, box tops and sides) like a scan would; ``clearance`` gives the exact distance
to the boxes, independent of the planner's voxel map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tadreamer.frames import FloatArray, Frame
from tadreamer.types import PointCloud

__all__ = ["BoxWorld", "box_world", "boxes_world", "floor_height"]


def floor_height(xy: FloatArray, amplitude: float) -> FloatArray:
    """Gentle rolling floor z(x, y) (m) used by box worlds; 0 when ``amplitude`` is 0."""
    x, y = xy[..., 0], xy[..., 1]
    return amplitude * (np.sin(0.35 * x) * np.cos(0.27 * y) + 0.5 * np.sin(0.11 * x + 0.19 * y))


@dataclass(frozen=True, eq=False)
class BoxWorld:
    """``boxes`` (B, 6) rows [xmin, ymin, zmin, xmax, ymax, zmax] m; ``wall_x`` or None; the scan."""

    size: tuple[float, float]
    boxes: FloatArray
    floor_amplitude: float
    cloud: PointCloud
    wall_x: float | None

    def clearance(self, points: FloatArray) -> FloatArray:
        """Exact Euclidean distance (N,) from points (N, 3) to the nearest box (0 inside)."""
        p = np.asarray(points, dtype=np.float64)[:, None, :]
        lo, hi = self.boxes[None, :, :3], self.boxes[None, :, 3:]
        d = np.maximum(np.maximum(lo - p, p - hi), 0.0)
        return np.sqrt((d**2).sum(axis=2)).min(axis=1) if len(self.boxes) else np.full(len(points), np.inf)

    def floor(self, xy: FloatArray) -> FloatArray:
        return floor_height(np.asarray(xy, dtype=np.float64), self.floor_amplitude)


def _box_surface(box: FloatArray, spacing: float, floor_amp: float) -> FloatArray:
    x0, y0, z0, x1, y1, z1 = box
    xs = np.arange(x0, x1 + 1e-9, spacing)
    ys = np.arange(y0, y1 + 1e-9, spacing)
    zs = np.arange(z0, z1 + 1e-9, spacing)
    top = np.stack(np.meshgrid(xs, ys, [z1], indexing="ij"), -1).reshape(-1, 3)
    sides = []
    for x in (x0, x1):
        sides.append(np.stack(np.meshgrid([x], ys, zs, indexing="ij"), -1).reshape(-1, 3))
    for y in (y0, y1):
        sides.append(np.stack(np.meshgrid(xs, [y], zs, indexing="ij"), -1).reshape(-1, 3))
    pts = np.concatenate([top, *sides])
    # Sides start at the local floor (boxes stand on an undulating floor).
    return pts[pts[:, 2] >= floor_height(pts[:, :2], floor_amp) - 1e-6]


def box_world(
    seed: int,
    size: tuple[float, float] = (40.0, 40.0),
    n_boxes: int = 30,
    wall_x: float | None = 20.0,
    wall_height: float = 3.0,
    floor_amplitude: float = 0.0,
    spacing: float = 0.1,
    keep_free: FloatArray | None = None,
    keep_radius: float = 1.5,
) -> BoxWorld:
    """A random box world in ``world`` (x in [0, size_x], y in [0, size_y], floor near z = 0).

    Boxes 0.4–2.5 m wide, 0.3–2.0 m tall, none within ``keep_radius`` of the ``keep_free``
    (K, 2|3) points; a wall 0.3 m thick across the whole width at ``wall_x`` (None: no wall).
    The scan has one point per ``spacing`` on the floor and on box tops and sides.
    """
    rng = np.random.default_rng(seed)
    sx, sy = size
    keep = np.zeros((0, 2)) if keep_free is None else np.asarray(keep_free, dtype=np.float64)[:, :2]
    boxes = []
    while len(boxes) < n_boxes:
        w, d = rng.uniform(0.4, 2.5, size=2)
        h = rng.uniform(0.3, 2.0)
        x0, y0 = rng.uniform(0, sx - w), rng.uniform(0, sy - d)
        if wall_x is not None and x0 < wall_x + 1.5 and x0 + w > wall_x - 1.5:
            continue
        cx = np.clip(keep[:, 0], x0, x0 + w)
        cy = np.clip(keep[:, 1], y0, y0 + d)
        if len(keep) and np.min(np.hypot(keep[:, 0] - cx, keep[:, 1] - cy)) < keep_radius:
            continue
        base = float(floor_height(np.array([[x0 + w / 2, y0 + d / 2]]), floor_amplitude)[0]) - 0.3
        boxes.append([x0, y0, base, x0 + w, y0 + d, base + 0.3 + h])
    if wall_x is not None:
        boxes.append([wall_x - 0.15, -0.5, -0.5, wall_x + 0.15, sy + 0.5, wall_height])
    return boxes_world(boxes, size, floor_amplitude, spacing, rng, wall_x)


def boxes_world(
    boxes: FloatArray | list,
    size: tuple[float, float],
    floor_amplitude: float = 0.0,
    spacing: float = 0.1,
    rng: np.random.Generator | int = 0,
    wall_x: float | None = None,
) -> BoxWorld:
    """A world with the given ``boxes`` (B, 6) [xmin, ymin, zmin, xmax, ymax, zmax] on the floor
    over [0, size_x] × [0, size_y]; scanned every ``spacing`` m with 5 mm noise."""
    rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
    sx, sy = size
    box_arr = np.asarray(boxes, dtype=np.float64).reshape(-1, 6)
    gx, gy = np.meshgrid(np.arange(0, sx + 1e-9, spacing), np.arange(0, sy + 1e-9, spacing), indexing="ij")
    floor = np.stack([gx.ravel(), gy.ravel()], axis=1)
    floor = np.column_stack([floor, floor_height(floor, floor_amplitude)])
    lo, hi = box_arr[None, :, :3], box_arr[None, :, 3:]
    inside = np.any(np.all((floor[:, None, :] > lo) & (floor[:, None, :] < hi), axis=2), axis=1)
    parts = [floor[~inside]] + [_box_surface(b, spacing, floor_amplitude) for b in box_arr]
    pts = np.concatenate(parts)
    pts = pts[(pts[:, 0] >= 0) & (pts[:, 0] <= sx) & (pts[:, 1] >= 0) & (pts[:, 1] <= sy)]
    pts = pts + rng.normal(0.0, 0.005, size=pts.shape)
    return BoxWorld((sx, sy), box_arr, floor_amplitude, PointCloud(pts, frame=Frame.WORLD), wall_x)
