"""Geometric feedback: can a calibrated video be grounded, and which candidate comes next.

The paper selects one video and trusts it. Calibration can say that the selected video's geometry
does not fit the measured cloud; planning on it then means planning on a wrong map. A video is
rejected (:func:`assess`) when its calibration

- carries a warning whose code says the result must not be used (too few points, nothing
  estimated, the scale at the edge of the search or at its bounds, low overlap, an implausible
  pose, no common rays: ``CalibrationWarning.must_not_use``);
- has a residual (trimmed RMSE) above ``max_rmse_m``, or none at all;
- leaves a scale axis unobservable that the route depends on (a *doubt*): the vertical axis when
  any waypoint flies (a rolling robot's height comes from the measured terrain, not the video), a
  horizontal axis when the calibrated waypoints span more than ``axis_extent_m`` along it. The
  axis then keeps its stage-1 value. Observability depends mostly on the scene and the first view
  (a low view of mostly ground leaves the vertical scale open), so a doubtful video gives way to
  the next valid candidate, but the last one is taken with its doubts recorded, and doubts alone
  never start a corrective round.

The other warnings (κ from the fallback, …) only qualify the result and are kept as notes.
After a rejection the next-best valid candidate of the same round is taken: the VLM selects
again among those not yet tried (as it selected the first), and annotates its modes; when none is
left, a corrective imagine round runs with :data:`GEOMETRIC_FIX` added to the generation prompt.
:func:`next_action` makes that choice from the attempts so far (records in, an action out); the
rules read warning codes, their typed ``axis`` and record fields, never a message's wording.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from tadreamer.calibration_record import CalibrationWarning, WarningCode
from tadreamer.io.feedback import Attempt, Fallback, Grounding, Verdict
from tadreamer.types import Mode, Waypoints

__all__ = [
    "GEOMETRIC_FIX",
    "Action",
    "CorrectiveRound",
    "Done",
    "GiveUp",
    "Grounding",
    "Pool",
    "Reselect",
    "Retry",
    "TakeSelection",
    "assess",
    "next_action",
]

#: Added to P_gen in a corrective round started by geometric feedback.
GEOMETRIC_FIX = (
    "Keep the scene's geometry rigid and consistent with the first frame; the camera moves smoothly "
    "from the robot's position, without jumps."
)


def assess(
    warnings: Sequence[CalibrationWarning],
    rmse: float,
    waypoints: Waypoints,
    *,
    max_rmse_m: float,
    axis_extent_m: float,
) -> Grounding:
    """Whether a calibration (its warnings, residual and calibrated ``start`` waypoints) grounds
    the video; see the module docstring for the rules. Decided on each warning's ``code`` (its
    ``must_not_use``) and ``axis``; the messages only go into the verdict's text."""
    reasons: list[str] = []
    doubts: list[str] = []
    notes: list[str] = []
    needed = _axes_the_route_needs(waypoints, axis_extent_m)
    for w in warnings:
        text = str(w)
        if w.code.must_not_use:
            reasons.append(text)
        elif w.code is WarningCode.UNOBSERVABLE_AXIS and w.axis in needed:
            doubts.append(f"{text} (the route depends on the {w.axis} scale: {needed[w.axis]})")
        else:
            notes.append(text)
    if not math.isfinite(rmse):
        reasons.append("no-residual: the calibration found no correspondences to measure its fit by")
    elif rmse > max_rmse_m:
        reasons.append(f"high-residual: trimmed RMSE {rmse:.3f} m is above max_rmse_m {max_rmse_m:g} m")
    return Grounding(not reasons and not doubts, tuple(reasons), tuple(notes), tuple(doubts))


def _axes_the_route_needs(waypoints: Waypoints, extent_m: float) -> dict[str, str]:
    """Axis → why the route depends on its scale."""
    p = waypoints.positions
    span = (p.max(axis=0) - p.min(axis=0)).tolist() if len(p) else [0.0, 0.0, 0.0]
    out = {
        axis: f"the waypoints span {span[k]:.2f} m along it"
        for k, axis in enumerate("xy")
        if span[k] > extent_m
    }
    if any(m is Mode.AIR for m in waypoints.modes):  # rolling, the height comes from the measured terrain
        out["z"] = "the route flies"
    return out


# --------------------------------------------------------------------------- the next action


@dataclass(frozen=True)
class Pool:
    """One finished imagine run as the feedback sees it: ``index`` 0 for the imagine stage, C for
    corrective round C; its ``selected`` candidate and its ``valid`` ones (with a video), in order."""

    index: int
    selected: str
    valid: tuple[str, ...]


@dataclass(frozen=True)
class TakeSelection:
    """Try the pool's own selection (the imagine stage's first, then each corrective round's)."""

    pool: int


@dataclass(frozen=True)
class Reselect:
    """Let the VLM choose among the pool's ``remaining`` valid candidates (not yet tried)."""

    pool: int
    remaining: tuple[str, ...]


@dataclass(frozen=True)
class Retry:
    """Try an earlier attempt's candidate again as the last resort ``fallback``."""

    attempt: Attempt
    fallback: Fallback


@dataclass(frozen=True)
class CorrectiveRound:
    """Imagine again with the geometric fix in P_gen (round ``number``, 1-based)."""

    number: int


@dataclass(frozen=True)
class Done:
    """The last attempt was accepted."""


@dataclass(frozen=True)
class GiveUp:
    """Nothing is left to try."""


Action = TakeSelection | Reselect | Retry | CorrectiveRound | Done | GiveUp


def next_action(
    attempts: Sequence[Attempt],
    pools: Sequence[Pool],
    *,
    enabled: bool,
    corrective_rounds: int,
    corrective_closed: bool = False,
    repair: bool = False,
) -> Action:
    """What to do after ``attempts`` (in order) over ``pools`` (the imagine stage's first, then the
    corrective rounds'): the first attempt takes the imagine selection; while feedback is
    ``enabled``, the next is the VLM's choice among the latest pool's valid candidates not yet
    tried (a new pool's own selection first); then, once, the first candidate rejected for doubts
    alone, taken with them; then a corrective round while fewer than ``corrective_rounds`` ran and
    none came back empty (``corrective_closed``); then, once and with ``repair`` allowed, the first
    plan-infeasible candidate planned with mode repair. Pure: records in, an action out."""
    if attempts and attempts[-1].verdict is Verdict.ACCEPTED:
        return Done()
    if not attempts:
        return TakeSelection(0)
    if not enabled:
        return GiveUp()
    tried = {a.candidate for a in attempts}
    for pool in reversed(pools):
        remaining = tuple(name for name in pool.valid if name not in tried)
        if remaining:
            fresh = len(remaining) == len(pool.valid)
            return TakeSelection(pool.index) if fresh else Reselect(pool.index, remaining)
    known = {name for pool in pools for name in pool.valid}
    fallbacks = {a.plan.fallback for a in attempts}
    if Fallback.DOUBTFUL not in fallbacks:
        doubtful = [a for a in attempts if a.verdict is Verdict.REJECTED and a.doubtful]
        if doubtful and doubtful[0].candidate in known:
            return Retry(doubtful[0], Fallback.DOUBTFUL)
    ran = len(pools) - 1
    if ran < corrective_rounds and not corrective_closed:
        return CorrectiveRound(ran + 1)
    if repair and Fallback.REPAIR not in fallbacks:
        blocked = [a for a in attempts if a.verdict is Verdict.PLAN_INFEASIBLE]
        if blocked and blocked[0].candidate in known:
            return Retry(blocked[0], Fallback.REPAIR)
    return GiveUp()
