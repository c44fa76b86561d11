"""Progress along the route: how much of it is still to go, and when the loop has stopped gaining.

A partial plan (the loop plans to an earlier waypoint when the whole rest of the route cannot be
planned yet) ends short of the goal by design, so the loop's stall check, which compares where
whole-route plans end, does not see it: on square seed 0 the robot stood in front of the step
for 8 iterations (5.5, 6.5 m), each partial plan taking it a few centimetres, until no plan was
left (at an earlier stop: 14 such iterations, then ``max_iterations``). :class:`RouteProgress`
counts the iterations in a row that bring the robot no :data:`PROGRESS_M` closer along the route
than its best so far; at ``[mission] stall_iterations`` of them the loop re-imagines from where it
stands, or, with the budget spent, stops with :meth:`RouteProgress.stuck`'s reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tadreamer.types import Waypoints

__all__ = ["PROGRESS_M", "RouteProgress", "to_go"]

#: An iteration counts as progress when the route still to go is at least this much (m) shorter
#: than the best so far (the re-calibration moves the route by centimetres from one iteration to
#: the next, and a braking robot creeps by as much).
PROGRESS_M = 0.25


def to_go(remaining: Waypoints) -> float:
    """The route still to go (m): the path through ``remaining`` (the robot, then the waypoints it
    has not reached, ``world``) to its end."""
    p = remaining.positions
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


@dataclass(frozen=True)
class RouteProgress:
    """The shortest route still to go (``best_m``) since the route was imagined, the iterations
    since it last shrank by :data:`PROGRESS_M` (``idle``), and the imagination round it belongs to
    (``round``: the re-imagination count; a new route starts over)."""

    best_m: float = math.inf
    idle: int = 0
    round: int = 0

    def update(self, to_go_m: float, round_: int) -> RouteProgress:
        """This iteration's route still to go (m) in imagination round ``round_``."""
        if round_ != self.round or to_go_m < self.best_m - PROGRESS_M:
            return RouteProgress(float(to_go_m), 0, round_)
        return RouteProgress(self.best_m, self.idle + 1, round_)

    def stuck(self, limit: int) -> str | None:
        """Why the loop gets no further on this route: ``limit`` (``stall_iterations``; 0: never)
        iterations in a row without progress; None while it still gains."""
        if limit <= 0 or self.idle < limit:
            return None
        return (
            f"{self.idle} iterations in a row brought the robot no {PROGRESS_M:g} m closer along "
            f"the route ({self.best_m:.2f} m still to go)"
        )
