"""Progress along the route: how far along it the robot has come, and when it has stopped gaining.

A partial plan (the loop plans to an earlier waypoint when the whole rest of the route cannot be
planned yet) ends short of the goal by design, so the loop's stall check, which compares where
whole-route plans end, does not see it: on square seed 0 the robot stood in front of the step
for 8 iterations (5.5, 6.5 m), each partial plan taking it a few centimetres, until no plan was
left (at an earlier stop: 14 such iterations, then ``max_iterations``). :class:`RouteProgress`
counts the iterations in a row that bring the robot no :data:`PROGRESS_M` farther along the route
(:func:`along`: its foot on the route's polyline, as the current calibration puts the route) than
its best so far; at ``[mission] stall_iterations`` of them the loop re-imagines from where it
stands, or, with the budget spent, stops with :meth:`RouteProgress.stuck`'s reason. The distance
*still to go* was tried first: an object goal's stop, refined once the object is measured, moved
the route's end 0.7 m out on slope seed 4 and hid the robot's creep (0.1 m per iteration) behind it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tadreamer.frames import FloatArray

__all__ = ["PROGRESS_M", "RouteProgress", "along"]

#: An iteration counts as progress when the robot is at least this much (m) farther along the
#: route than its best so far (the re-calibration moves the route by centimetres from one
#: iteration to the next, and a braking robot creeps by as much).
PROGRESS_M = 0.25


def along(route: FloatArray, position: FloatArray) -> tuple[float, float]:
    """How far along ``route`` (its waypoints, (N, 3), ``world``) the point of it nearest to
    ``position`` lies, and the route's length (m)."""
    P = np.asarray(route, dtype=np.float64).reshape(-1, 3)
    p = np.asarray(position, dtype=np.float64)
    if len(P) < 2:
        return 0.0, 0.0
    a, ab = P[:-1], np.diff(P, axis=0)
    length = np.linalg.norm(ab, axis=1)
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(length**2, 1e-12), 0.0, 1.0)
    k = int(np.argmin(np.linalg.norm(a + u[:, None] * ab - p, axis=1)))
    s = float(length[:k].sum() + u[k] * length[k])
    return s, float(length.sum())


@dataclass(frozen=True)
class RouteProgress:
    """The farthest the robot has come along the route (``best_m``, of ``length_m``) since it
    was imagined, the iterations since that last grew by :data:`PROGRESS_M` (``idle``), and the
    imagination round it belongs to (``round``: the re-imagination count; a new route starts over)."""

    best_m: float = -math.inf
    length_m: float = 0.0
    idle: int = 0
    round: int = 0

    def update(self, along_m: float, length_m: float, round_: int) -> RouteProgress:
        """This iteration's position along the route (m, :func:`along`) in imagination round ``round_``."""
        if round_ != self.round or along_m > self.best_m + PROGRESS_M:
            return RouteProgress(float(along_m), float(length_m), 0, round_)
        return RouteProgress(self.best_m, float(length_m), self.idle + 1, round_)

    def stuck(self, limit: int) -> str | None:
        """Why the loop gets no further on this route: ``limit`` (``stall_iterations``; 0: never)
        iterations in a row without progress; None while it still gains."""
        if limit <= 0 or self.idle < limit:
            return None
        return (
            f"{self.idle} iterations in a row brought the robot no {PROGRESS_M:g} m farther along "
            f"the route ({self.best_m:.2f} of its {self.length_m:.2f} m)"
        )
