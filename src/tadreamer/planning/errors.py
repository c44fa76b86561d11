"""Planner errors: the one a user sees when no feasible trajectory exists."""

from __future__ import annotations

from tadreamer.errors import TadreamerError
from tadreamer.types import Mode

__all__ = ["PlanningInfeasibleError"]


class PlanningInfeasibleError(TadreamerError):
    """No collision-free, limit-respecting trajectory exists for one segment of the mission.

    The message names the segment, its mode and the input waypoints it spans (0-based indices
    into the waypoints file), e.g. ``segment 2 (ground, waypoints 5→8) is blocked: …``.
    """

    def __init__(self, segment: int, mode: Mode | str, first: int, last: int, reason: str) -> None:
        self.segment = segment
        self.mode = Mode(mode)
        self.first_waypoint = first
        self.last_waypoint = last
        self.reason = reason
        span = f"waypoint {first}" if first == last else f"waypoints {first}→{last}"
        super().__init__(f"segment {segment} ({self.mode.value}, {span}) is blocked: {reason}")
