"""Goal refinement: one re-imagination from close to the goal, so the stop is imagined from nearby.

The route's end is imagined from the start pose, often 6-12 m away: the farther a point of an
imagined route is from its first camera, the more of the video's geometric distortion it carries,
and calibrating the imagined cloud against the grown map does not remove the route's own part of
it (on seeds 0-2 most closed-loop misses stopped at their calibrated goal, 0.6-1.4 m from the true
one). An imagination from near the goal extrapolates less, sees the target large and has dense
measured support around it. So once per mission, when the robot's commanded position is within
``[mission] refine_goal_m`` (x-y) of the goal, or when it arrives at the goal before that (a short
route, or a decision point that skipped the band), the loop re-imagines from where it stands
(:func:`tadreamer.mission.reimagine.reimagine_here`, counted in the re-imagination spend with
:data:`REFINE_REASON`) and the new route's end replaces the goal and the rest of the route.

The refinement must never cost the mission its goal: when its imagination fails the loop goes on
with the route it had; when the new route's cold calibration is voided, :class:`Fallback` puts the
old route and its calibration back.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from tadreamer.calibration import Calibration
from tadreamer.frames import FloatArray
from tadreamer.mission.measured_map import MeasuredMap
from tadreamer.mission.reimagine import ReimaginationSpend
from tadreamer.mission.world import Imagination
from tadreamer.types import PointCloud, Waypoints

__all__ = [
    "PAST_M",
    "REFINE_FRAMES",
    "REFINE_ITERATIONS",
    "REFINE_REASON",
    "Fallback",
    "Refinement",
    "refine_due",
    "refine_support",
]

#: The reason string of a refinement round (iteration.json, summary.json).
REFINE_REASON = "refine the goal from close by"
#: The refined route's cold calibration fits the voxels of this many last frames (the one it was
#: imagined from): against the whole grown map, which surrounds the robot far beyond the camera's
#: view, all four refinements tried on seeds 0-2 were voided (low overlap, implausible pose). One
#: close-up frame leaves the per-axis scale ill-determined (slope seed 5, kfc seed 4), but three
#: frames, measured on 41 cells, won those two and lost three others (docs/benchmarks.md).
REFINE_FRAMES = 1
#: A robot this far (m) beyond the goal, along the direction the route was imagined in, does not
#: refine: imagined from there, an object goal is approached from its far side (red-box-2 seed 2
#: landed 1.5 m past the box, refined there and put the stop behind the box: 0.31 m → 1.78 m).
PAST_M = 0.5
#: A refinement takes this many iterations: the round, then the plan to the new goal.
REFINE_ITERATIONS = 2


def refine_due(
    *,
    refine_m: float,
    position: FloatArray,
    goal: FloatArray,
    imagined_from: FloatArray,
    spend: ReimaginationSpend,
    arrived: bool = False,
    iterations_left: int = REFINE_ITERATIONS,
    same_mode: bool = True,
) -> bool:
    """Whether to refine the goal now: refinement on (``refine_m`` > 0), not made yet in this
    mission, budget left, the robot (``position``, ``world``) within ``refine_m`` (x-y) of
    ``goal`` or ``arrived`` at it, and the current route imagined from farther than ``refine_m``
    from the goal (``imagined_from``: its first camera; a route imagined from close by is
    what a refinement would give), and :data:`REFINE_ITERATIONS` left under ``max_iterations``
    (``iterations_left``; a goal reached must not become a stop on the iteration limit), the
    robot not more than :data:`PAST_M` beyond the goal, and in the goal's mode (``same_mode``):
    a refinement from the hover before a landing
    re-imagined the descent mid-flight and did worse on notice seeds 0-2 (one plan then climbed
    into the unmeasured ceiling, one stop moved 0.67 m off); there it waits for the arrival."""
    if refine_m <= 0 or spend.left == 0 or any(r.reason == REFINE_REASON for r in spend.rounds):
        return False
    if iterations_left < REFINE_ITERATIONS or not same_mode:
        return False
    g = np.asarray(goal, dtype=np.float64)[:2]
    p = np.asarray(position, dtype=np.float64)[:2]
    along = g - np.asarray(imagined_from, dtype=np.float64)[:2]
    far = float(np.hypot(*along)) > refine_m
    near = float(np.hypot(*(p - g))) <= refine_m
    past = far and float(np.dot(p - g, along)) / float(np.hypot(*along)) > PAST_M
    return far and (near or arrived) and not past


def refine_support(measured: MeasuredMap) -> FloatArray:
    """The measured points (``world``) the refined route's cold calibration fits: those of the
    frame it was imagined from (:data:`REFINE_FRAMES`), what the first calibration had too."""
    return measured.recent(REFINE_FRAMES).points


@dataclass(frozen=True, eq=False)
class Fallback:
    """The route a refinement replaced, to put back when the new route's calibration is voided:
    the imagination, its odometry pose, fused cloud, waypoints (``start``), image hfov, the last
    calibration used, the route progress and the measured frame it was imagined from (world;
    its cold calibrations fit that frame)."""

    imagination: Imagination
    T_world_start: FloatArray
    fused: PointCloud
    route_start: Waypoints
    image_hfov: float
    calibration: Calibration | None
    progress: int
    frame: FloatArray

    def note(self, voiding: str) -> str:
        """What the iteration's notes say when the fallback is taken."""
        return (
            f"the goal refinement's calibration is voided ({voiding}); "
            "the goal and route from before it are kept"
        )


@dataclass(frozen=True)
class Refinement:
    """Where a mission's goal refinement stands; the loop holds one and asks it, and each step
    returns the next state (the loop keeps no flags of its own). ``refine_m``: ``[mission]
    refine_goal_m``; ``replaced``: the route a round just replaced, until the new route is
    calibrated (:meth:`calibrated`); ``refined``: the route is a refinement's, calibrated;
    ``arrived``: the robot reached its calibrated goal with the refinement still due."""

    refine_m: float
    replaced: Fallback | None = None
    refined: bool = False
    arrived: bool = False

    @property
    def holds_goal(self) -> bool:
        """Whether the route's goal is a refinement's (calibrated or about to be): a voided
        calibration does not re-imagine it away, and it calibrates on :func:`refine_support`."""
        return self.replaced is not None or self.refined

    def support(self, measured: MeasuredMap) -> FloatArray:
        """The measured points (``world``) this iteration's calibration fits."""
        return refine_support(measured) if self.holds_goal else measured.points

    def calibrated(self, voided: bool) -> tuple[Refinement, Fallback | None]:
        """After the iteration's calibration (``voided``: it must not be used): the next state,
        and the route to put back when it was a refined route's first calibration and voided."""
        back = self.replaced if voided else None
        refined = self.refined or (self.replaced is not None and not voided)
        return replace(self, replaced=None, refined=refined), back

    def due(
        self,
        *,
        position: FloatArray,
        goal: FloatArray,
        imagined_from: FloatArray,
        spend: ReimaginationSpend,
        iterations_left: int,
        same_mode: bool = True,
        arrived: bool | None = None,
    ) -> bool:
        """:func:`refine_due` with this mission's ``refine_m`` and, unless given, its ``arrived``."""
        return refine_due(
            refine_m=self.refine_m,
            position=position,
            goal=goal,
            imagined_from=imagined_from,
            spend=spend,
            arrived=self.arrived if arrived is None else arrived,
            iterations_left=iterations_left,
            same_mode=same_mode,
        )

    def made(self, fallback: Fallback) -> Refinement:
        """A round is made now; ``fallback`` is the route it replaces."""
        return replace(self, replaced=fallback, arrived=False)

    def passed(self) -> Refinement:
        """No round this iteration: an arrival that did not lead to one is forgotten."""
        return replace(self, arrived=False)

    def arrive(self) -> Refinement:
        """At the calibrated goal with the refinement due: refine before the goal counts."""
        return replace(self, arrived=True)

    def rerouted(self) -> Refinement:
        """A round (of any reason) gave a new route: it is no refinement's until calibrated."""
        return replace(self, refined=False)

    def failed(self) -> tuple[Refinement, bool]:
        """A round gave no route: the next state, and whether that round was the refinement."""
        return replace(self, replaced=None), self.replaced is not None
