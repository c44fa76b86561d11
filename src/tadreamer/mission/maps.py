"""The planning maps of one replan, each distinct one built once.

A replan tries the whole rest of the route, then shorter prefixes of it
(:func:`~tadreamer.mission.loop.run_mission`'s ``_plan``), and after a failed plan the same
route on the map plus the floor seen empty above (:mod:`tadreamer.mission.floor`). The waypoints
enter a map only through what they select of the clouds (:class:`~tadreamer.planning.mapping.
MapSelection`: the corridor's points and the grid's box), and a shorter route's corridor often
holds the same points as the whole route's: on red-box-2 seed 0, 4 of the mission's 19 builds
were such repeats, 0.5 s each. :class:`MapBuilds` builds a map only for a selection it has not
built in this replan (of the last two); a repeat is the very map the build would have made.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tadreamer.frames import FloatArray
from tadreamer.mission.measured_map import MeasuredMap
from tadreamer.planning import RobotConfig
from tadreamer.planning.mapping import MapSelection, PlanningMap, build_selected, select_map
from tadreamer.types import PointCloud

__all__ = ["MapBuilds"]


@dataclass
class MapBuilds:
    """Maps on ``measured`` (its cloud and viewpoints) with the calibrated ``imagined`` cloud,
    for ``robot``; ``built`` counts the maps actually built, ``reused`` the repeats served."""

    measured: MeasuredMap
    imagined: PointCloud | None
    robot: RobotConfig
    built: int = 0
    reused: int = 0
    _cloud: PointCloud | None = field(default=None, repr=False)
    _made: list[tuple[MapSelection, FloatArray | None, FloatArray | None, PlanningMap]] = field(
        default_factory=list, repr=False
    )

    def build(
        self,
        include: FloatArray,
        start: FloatArray | None,
        floor: tuple[PointCloud, FloatArray, FloatArray] | None = None,
    ) -> PlanningMap:
        """The map :func:`~tadreamer.planning.build_map` builds for ``include`` and ``start``
        on the measured cloud, or with ``floor`` = (cloud, viewpoints, floor points) on that
        cloud (:func:`~tadreamer.mission.floor.with_floor`'s); built once per selection."""
        if floor is None:
            if self._cloud is None:
                self._cloud = self.measured.cloud()
            cloud, viewpoints, extra = self._cloud, self.measured.viewpoints, None
        else:
            cloud, viewpoints, extra = floor
        sel = select_map(cloud, self.robot, include, viewpoints=viewpoints, imagined=self.imagined)
        s = None if start is None else np.asarray(start, dtype=np.float64)
        for other, other_start, other_floor, world in self._made:
            if _same(other_start, s) and _same(other_floor, extra) and sel.same(other):
                self.reused += 1
                return world
        world = build_selected(sel, cloud, self.robot, viewpoints=viewpoints, start=s, imagined=self.imagined)
        self.built += 1
        # the last two only: a repeat follows what it repeats, and each map holds tens of MB
        self._made = [*self._made[-1:], (sel, s, None if extra is None else extra.copy(), world)]
        return world


def _same(a: FloatArray | None, b: FloatArray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and bool(np.array_equal(a, b))
