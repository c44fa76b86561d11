"""The measured map the mission grows: every ToF frame, through the odometry, into voxels.

One point per voxel (the latest return that fell in it), the viewpoint that measured it and the
iteration it was last seen in. Memory is bounded: beyond ``max_points`` voxels the ones seen
longest ago go first (the robot has moved on from them). Every update is a few array operations
over the map and the new frame (no per-point Python). The map is immutable: :meth:`add` returns
a new one, so each iteration's record keeps the map it planned on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
    ``voxel`` (m) and ``max_points`` as built; ``updates`` counts the frames added.
    ``keys_sorted`` (N,) the points' voxel keys ascending and ``key_order`` (N,) the point of
    each: kept by :meth:`add` so the next update merges instead of sorting the map (None: made
    when needed)."""

    voxel: float
    max_points: int
    points: FloatArray
    viewpoint: NDArray[np.int64]
    seen: NDArray[np.int64]
    viewpoints: FloatArray
    updates: int = 0
    keys_sorted: NDArray[np.int64] | None = field(default=None, repr=False)
    key_order: NDArray[np.int64] | None = field(default=None, repr=False)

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
        """This map with the returns ``points_world`` (M, 3) measured from ``origin`` (3,) added.

        The map's points in the order they were last measured: those the frame did not touch as
        they were, then the frame's latest return per voxel in its order. The work is a sort of
        the frame and merges with the map's sorted keys (kept from the last update), not a sort
        of the whole map: O(M log M + N)."""
        new = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        new = new[np.isfinite(new).all(axis=1)]
        stamp = self.updates + 1
        vps = np.vstack([self.viewpoints, np.asarray(origin, dtype=np.float64).reshape(1, 3)])
        n_old = len(self.points)
        knew = self._keys(new)
        # the latest return per voxel of the frame: unique over the reversed order keeps the last
        uk, first_rev = np.unique(knew[::-1], return_index=True)
        last = len(knew) - 1 - first_rev  # (U,) index into ``new``, in key order like ``uk``
        ks, order = self._sorted_keys()
        hit = np.zeros(len(uk), dtype=bool)
        pos = np.searchsorted(ks, uk)
        if n_old:
            hit = ks[np.minimum(pos, n_old - 1)] == uk
        old_keep = np.ones(n_old, dtype=bool)
        old_keep[order[pos[hit]]] = False  # a voxel the frame measured again holds its new return
        new_rank = np.empty(len(uk), dtype=np.int64)  # each new voxel's place among the frame's
        new_rank[np.argsort(last, kind="stable")] = np.arange(len(uk))
        new_voxels = int(old_keep.sum()) + len(uk) - n_old  # the map held one point per voxel already
        seen_all = np.concatenate([self.seen[old_keep], np.full(len(uk), stamp, dtype=np.int64)])
        dropped = 0
        survive = np.ones(len(seen_all), dtype=bool)
        if len(seen_all) > self.max_points:
            dropped = len(seen_all) - self.max_points
            survive = _most_recent(seen_all, self.max_points)
        n_kept_old = int(old_keep.sum())
        old_surv, new_surv = survive[:n_kept_old], survive[n_kept_old:]
        old_idx = np.flatnonzero(old_keep)[old_surv]
        new_sorted_idx = np.sort(last)[new_surv]
        points = np.concatenate([self.points[old_idx], new[new_sorted_idx]])
        vidx = np.concatenate(
            [self.viewpoint[old_idx], np.full(len(new_sorted_idx), len(vps) - 1, dtype=np.int64)]
        )
        seen = seen_all[survive]
        # the sorted keys of the grown map: the old ones that stay, merged with the frame's
        place = np.full(n_old, -1, dtype=np.int64)
        place[old_idx] = np.arange(len(old_idx))
        stay = place[order] >= 0
        ks_old, order_old = ks[stay], place[order[stay]]
        new_place = np.cumsum(new_surv) - 1 + len(old_idx)  # grown-map index per frame voxel (rank order)
        in_map = new_surv[new_rank]  # per key of ``uk``
        at = np.searchsorted(ks_old, uk[in_map])
        keys_sorted = np.insert(ks_old, at, uk[in_map])
        key_order = np.insert(order_old, at, new_place[new_rank[in_map]])
        # drop viewpoints no point refers to (ascending, as np.unique would renumber them)
        used = np.flatnonzero(np.bincount(vidx, minlength=len(vps)))
        renumber = np.zeros(len(vps), dtype=np.int64)
        renumber[used] = np.arange(len(used))
        grown = MeasuredMap(
            self.voxel,
            self.max_points,
            points,
            renumber[vidx],
            seen,
            vps[used],
            stamp,
            keys_sorted,
            key_order,
        )
        return grown, MapUpdate(len(new), new_voxels, dropped, len(points))

    def _sorted_keys(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The points' voxel keys in ascending order and, per key, the index of its point."""
        if self.keys_sorted is not None and self.key_order is not None:
            return self.keys_sorted, self.key_order
        keys = self._keys(self.points)
        order = np.argsort(keys, kind="stable")
        return keys[order], order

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


def _most_recent(seen: NDArray[np.int64], count: int) -> NDArray[np.bool_]:
    """Which of the voxels (N,) to keep: the ``count`` seen most recently, among voxels seen in
    the same update the earlier ones (a stable sort by descending ``seen``, by counting)."""
    per = np.bincount(seen)
    at_least = np.cumsum(per[::-1])[::-1]  # voxels seen in update s or later
    s_star = int(np.flatnonzero(at_least >= count)[-1])
    above = seen > s_star
    tie = seen == s_star
    keep: NDArray[np.bool_] = above | (tie & (np.cumsum(tie) <= count - int(above.sum())))
    return keep
