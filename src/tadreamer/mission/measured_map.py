"""The measured map the mission grows: every ToF frame, through the odometry, into voxels.

One point per voxel (the latest return that fell in it), the viewpoint that measured it and the
iteration it was last seen in. Memory is bounded: beyond ``max_points`` voxels the ones seen
longest ago go first (the robot has moved on from them). Every update is a few array operations
over the map and the new frame (no per-point Python). The map is immutable: :meth:`add` returns
a new one, so each iteration's record keeps the map it planned on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame, transform_points
from tadreamer.types import PointCloud

__all__ = ["MapUpdate", "MeasuredMap"]

#: Voxel indices are packed into one int64 key; each axis spans ±2^20 voxels.
_AXIS_BITS = 21
_AXIS_HALF = 1 << (_AXIS_BITS - 1)


@dataclass(frozen=True)
class MapUpdate:
    """What one :meth:`MeasuredMap.add` did: returns offered, voxels new, voxels dropped, size."""

    returns: int
    new_voxels: int
    dropped: int
    points: int

    def to_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class MeasuredMap:
    """Voxelised measured points in ``world``: ``points`` (N, 3), ``viewpoint`` (N,) index into
    ``viewpoints`` (K, 3) (the sensor origins), ``seen`` (N,) the update each was last seen in;
    ``voxel`` (m) and ``max_points`` as built; ``updates`` counts the frames added."""

    voxel: float
    max_points: int
    points: FloatArray
    viewpoint: NDArray[np.int64]
    seen: NDArray[np.int64]
    viewpoints: FloatArray
    updates: int = 0

    @classmethod
    def empty(cls, voxel: float = 0.05, max_points: int = 200_000) -> MeasuredMap:
        if not (np.isfinite(voxel) and voxel > 0):
            raise ValidationError(f"map voxel must be > 0 m, but got {voxel}")
        if max_points < 1:
            raise ValidationError(f"map max_points must be >= 1, but got {max_points}")
        z = np.zeros(0, dtype=np.int64)
        return cls(float(voxel), int(max_points), np.zeros((0, 3)), z, z, np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.points)

    def add(self, points_world: FloatArray, origin: FloatArray) -> tuple[MeasuredMap, MapUpdate]:
        """This map with the returns ``points_world`` (M, 3) measured from ``origin`` (3,) added."""
        new = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        new = new[np.isfinite(new).all(axis=1)]
        stamp = self.updates + 1
        vps = np.vstack([self.viewpoints, np.asarray(origin, dtype=np.float64).reshape(1, 3)])
        allp = np.vstack([self.points, new])
        vidx = np.concatenate([self.viewpoint, np.full(len(new), len(vps) - 1, dtype=np.int64)])
        seen = np.concatenate([self.seen, np.full(len(new), stamp, dtype=np.int64)])
        keys = self._keys(allp)
        # the latest point per voxel: unique over the reversed order keeps the last occurrence
        _, first_rev = np.unique(keys[::-1], return_index=True)
        keep = np.sort(len(keys) - 1 - first_rev)
        new_voxels = len(keep) - len(self.points)  # the map held one point per voxel already
        dropped = 0
        if len(keep) > self.max_points:
            order = np.argsort(-seen[keep], kind="stable")  # most recently seen first
            dropped = len(keep) - self.max_points
            keep = np.sort(keep[order[: self.max_points]])
        points, vidx, seen = allp[keep], vidx[keep], seen[keep]
        used, vidx = np.unique(vidx, return_inverse=True)  # drop viewpoints no point refers to
        grown = MeasuredMap(
            self.voxel, self.max_points, points, vidx.astype(np.int64), seen, vps[used], stamp
        )
        return grown, MapUpdate(len(new), new_voxels, dropped, len(points))

    def recent(self, updates: int) -> MeasuredMap:
        """The voxels seen in the last ``updates`` frames: what the robot measured lately, from
        poses whose odometry has drifted little from each other (older voxels, measured through an
        estimate that has drifted since, make ground look thick or stepped)."""
        keep = self.seen > self.updates - updates
        used, vidx = np.unique(self.viewpoint[keep], return_inverse=True)
        return MeasuredMap(
            self.voxel,
            self.max_points,
            self.points[keep],
            vidx.astype(np.int64),
            self.seen[keep],
            self.viewpoints[used],
            self.updates,
        )

    def cloud(self) -> PointCloud:
        """The map as a ``world`` cloud with its ``viewpoint`` attribute (as the planner reads it)."""
        return PointCloud(self.points, {"viewpoint": self.viewpoint}, Frame.WORLD)

    def in_frame(self, T_frame_world: FloatArray, frame: Frame) -> PointCloud:
        """The map's points in another frame (e.g. ``start`` for calibration)."""
        return PointCloud(transform_points(T_frame_world, self.points), {}, frame)

    def _keys(self, points: FloatArray) -> NDArray[np.int64]:
        idx = np.floor(points / self.voxel).astype(np.int64) + _AXIS_HALF
        if len(idx) and (idx.min() < 0 or idx.max() >= (1 << _AXIS_BITS)):
            raise ValidationError(f"map points lie beyond ±{_AXIS_HALF * self.voxel:.0f} m of the origin")
        return (idx[:, 0] << (2 * _AXIS_BITS)) | (idx[:, 1] << _AXIS_BITS) | idx[:, 2]
