"""A small tf buffer: /tf_static, /tf and odometry edges, looked up at a stamp (no ROS needed).

tf is a tree: every child frame has one parent. Static edges (``/tf_static``) hold at all times;
dynamic edges (``/tf``, and each Odometry message as ``frame_id → child_frame_id``) keep a
bounded history and are interpolated between the two samples around the asked stamp (linear
translation, slerp rotation). A stamp beyond an edge's newest sample by more than the tolerance is
*stale* (the transform has not arrived yet: retry); one before its history is *expired*; a frame
not in the tree is *missing*. Each raises :class:`TransformUnavailableError` with the reason, so the
node can report it and retry instead of crashing. Kept free of rospy, so a ROS 2 adapter reuses it.
"""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass

import numpy as np

from tadreamer.errors import TadreamerError
from tadreamer.frames import (
    FloatArray,
    invert_transform,
    make_transform,
    quaternion_from_rotation,
    rotation_from_quaternion,
)
from tadreamer.io.ros_messages.tf import StampedTransform, tf_frame_name

__all__ = ["TfBuffer", "TransformUnavailableError"]


class TransformUnavailableError(TadreamerError):
    """No transform between two frames at a stamp; ``reason`` is "missing", "stale" or "expired"."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass
class _Edge:
    parent: str
    static: bool
    stamps: list[int]
    matrices: list[FloatArray]


class TfBuffer:
    """Thread-safe: callbacks add, the mission's worker looks up. ``history_ns`` bounds each
    dynamic edge's memory; ``tolerance_ns`` is how far a lookup may reach past the newest sample."""

    def __init__(self, history_ns: int = 30_000_000_000, tolerance_ns: int = 100_000_000) -> None:
        self.history_ns = int(history_ns)
        self.tolerance_ns = int(tolerance_ns)
        self._edges: dict[str, _Edge] = {}
        self._lock = threading.Lock()

    def add(self, transform: StampedTransform, static: bool = False) -> None:
        """Add ``T_parent_child`` at its stamp; a child that changes parent starts a new edge."""
        child, parent = tf_frame_name(transform.child), tf_frame_name(transform.parent)
        with self._lock:
            edge = self._edges.get(child)
            if edge is None or edge.parent != parent or edge.static != static:
                edge = _Edge(parent, static, [], [])
                self._edges[child] = edge
            if static:
                edge.stamps, edge.matrices = [transform.stamp_ns], [np.asarray(transform.matrix)]
                return
            i = bisect.bisect_right(edge.stamps, transform.stamp_ns)
            if i and edge.stamps[i - 1] == transform.stamp_ns:
                edge.matrices[i - 1] = np.asarray(transform.matrix)
            else:
                edge.stamps.insert(i, transform.stamp_ns)
                edge.matrices.insert(i, np.asarray(transform.matrix))
            cut = bisect.bisect_left(edge.stamps, edge.stamps[-1] - self.history_ns)
            if cut:
                del edge.stamps[:cut], edge.matrices[:cut]

    def frames(self) -> set[str]:
        with self._lock:
            return set(self._edges) | {e.parent for e in self._edges.values()}

    def latest_stamp(self, frame: str) -> int | None:
        """The newest sample of ``frame``'s edge to its parent (None when it has none)."""
        with self._lock:
            edge = self._edges.get(tf_frame_name(frame))
            return None if edge is None or not edge.stamps else edge.stamps[-1]

    def lookup(self, target: str, source: str, stamp_ns: int) -> FloatArray:
        """``T_target_source`` (4×4: maps ``source`` points into ``target``) at ``stamp_ns``."""
        target, source = tf_frame_name(target), tf_frame_name(source)
        if target == source:
            return np.eye(4)
        with self._lock:
            up_source = self._chain(source)
            up_target = self._chain(target)
            common = next((f for f, _ in up_source if f in {g for g, _ in up_target}), None)
            if common is None:
                known = ", ".join(sorted(set(self._edges) | {e.parent for e in self._edges.values()}))
                raise TransformUnavailableError(
                    f"no transform {target} → {source} (frames known: {known or 'none'})", "missing"
                )
            T_common_source = self._compose(up_source, common, stamp_ns)
            T_common_target = self._compose(up_target, common, stamp_ns)
        return invert_transform(T_common_target) @ T_common_source

    # ------------------------------------------------------------------ internals (lock held)

    def _chain(self, frame: str) -> list[tuple[str, str | None]]:
        """``frame`` and its ancestors, each with the child it was reached from."""
        out: list[tuple[str, str | None]] = [(frame, None)]
        seen = {frame}
        while (edge := self._edges.get(out[-1][0])) is not None and edge.parent not in seen:
            out.append((edge.parent, out[-1][0]))
            seen.add(edge.parent)
        return out

    def _compose(self, chain: list[tuple[str, str | None]], common: str, stamp_ns: int) -> FloatArray:
        T = np.eye(4)
        for frame, _ in chain:
            if frame == common:
                return T
            T = self._at(frame, stamp_ns) @ T
        return T

    def _at(self, child: str, stamp_ns: int) -> FloatArray:
        edge = self._edges[child]
        if edge.static:
            return edge.matrices[0]
        stamps = edge.stamps
        name = f"{edge.parent} → {child}"
        if stamp_ns > stamps[-1]:
            if stamp_ns - stamps[-1] <= self.tolerance_ns:
                return edge.matrices[-1]
            late = (stamp_ns - stamps[-1]) / 1e9
            raise TransformUnavailableError(f"transform {name} is {late:.2f} s older than the stamp", "stale")
        if stamp_ns < stamps[0]:
            if stamps[0] - stamp_ns <= self.tolerance_ns:
                return edge.matrices[0]
            early = (stamps[0] - stamp_ns) / 1e9
            raise TransformUnavailableError(
                f"transform {name} at a stamp {early:.2f} s before its history", "expired"
            )
        i = bisect.bisect_left(stamps, stamp_ns)
        if stamps[i] == stamp_ns:
            return edge.matrices[i]
        a, b = stamps[i - 1], stamps[i]
        return interpolate(edge.matrices[i - 1], edge.matrices[i], (stamp_ns - a) / (b - a))


def interpolate(A: FloatArray, B: FloatArray, s: float) -> FloatArray:
    """The pose ``s`` (0..1) of the way from ``A`` to ``B``: linear translation, slerp rotation."""
    qa, qb = quaternion_from_rotation(A[:3, :3]), quaternion_from_rotation(B[:3, :3])
    dot = float(np.dot(qa, qb))
    if dot < 0:
        qb, dot = -qb, -dot
    if dot > 0.9995:
        q = qa + s * (qb - qa)
    else:
        theta = np.arccos(dot)
        q = (np.sin((1 - s) * theta) * qa + np.sin(s * theta) * qb) / np.sin(theta)
    q = q / np.linalg.norm(q)
    return make_transform(rotation_from_quaternion(q), (1 - s) * A[:3, 3] + s * B[:3, 3])
