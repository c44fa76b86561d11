"""The feedback's choice of the next action: records in, an action out (no run folder, no VLM)."""

from __future__ import annotations

import pytest

from tadreamer.errors import ValidationError
from tadreamer.io.feedback import (
    Attempt,
    AttemptPlan,
    BlockedLeg,
    Fallback,
    Verdict,
    attempt_from_dict,
    attempt_to_dict,
)
from tadreamer.pipeline.feedback import (
    CorrectiveRound,
    Done,
    GiveUp,
    Pool,
    Reselect,
    Retry,
    TakeSelection,
    next_action,
)

POOL = Pool(0, "round-1/candidate-0", ("round-1/candidate-0", "round-1/candidate-1", "round-1/candidate-2"))


def _attempt(number, candidate, verdict, *, doubtful=False, fallback=None):
    plan = AttemptPlan(
        number, candidate, f"imagine/{candidate}.mp4", "imagine/modes.json", "why", fallback=fallback
    )
    return Attempt(plan, verdict, ("reason",), "calibrate", {}, doubtful=doubtful)


def _next(attempts, pools=(POOL,), **kw):
    kw = {"enabled": True, "corrective_rounds": 1, **kw}
    return next_action(attempts, pools, **kw)


def test_the_first_attempt_is_the_selection_and_an_accepted_one_ends():
    assert _next([]) == TakeSelection(0)
    assert _next([_attempt(1, POOL.selected, Verdict.ACCEPTED)]) == Done()


def test_after_a_rejection_the_vlm_chooses_among_the_untried_valid_candidates():
    first = _attempt(1, POOL.selected, Verdict.REJECTED)
    assert _next([first]) == Reselect(0, POOL.valid[1:])
    assert _next([first], enabled=False) == GiveUp()


def test_the_first_doubtful_candidate_is_retried_once_before_a_corrective_round():
    a = [_attempt(i + 1, name, Verdict.REJECTED, doubtful=i == 1) for i, name in enumerate(POOL.valid)]
    assert _next(a) == Retry(a[1], Fallback.DOUBTFUL)
    retried = [*a, _attempt(4, POOL.valid[1], Verdict.REJECTED, fallback=Fallback.DOUBTFUL)]
    assert _next(retried) == CorrectiveRound(1)
    fresh = Pool(1, "imagine-1/round-1/candidate-0", ("imagine-1/round-1/candidate-0",))
    assert _next(retried, (POOL, fresh)) == TakeSelection(1)  # a new pool's own selection first
    assert _next(retried, corrective_closed=True) == GiveUp()


def test_the_repair_fallback_takes_the_first_plan_infeasible_candidate_once():
    a = [_attempt(i + 1, name, Verdict.PLAN_INFEASIBLE) for i, name in enumerate(POOL.valid)]
    assert _next(a, corrective_rounds=0) == GiveUp()
    assert _next(a, corrective_rounds=0, repair=True) == Retry(a[0], Fallback.REPAIR)
    repaired = [*a, _attempt(4, POOL.valid[0], Verdict.PLAN_INFEASIBLE, fallback=Fallback.REPAIR)]
    assert _next(repaired, corrective_rounds=0, repair=True) == GiveUp()


def test_an_attempt_round_trips_through_its_run_json_form():
    plan = AttemptPlan(
        2, "round-1/candidate-1", "imagine/v.mp4", "feedback/attempt-2/modes.json", "VLM", "repair"
    )
    leg = BlockedLeg(1, "ground", 3, 5, "blocked")
    attempt = Attempt(
        plan, Verdict.PLAN_INFEASIBLE, ("segment 1 …",), "plan", {"plan": {"a": "sha256:0"}}, leg=leg
    )
    data = attempt_to_dict(attempt)
    assert data["verdict"] == "plan-infeasible" and data["leg"]["first_waypoint"] == 3
    assert attempt_from_dict(data) == attempt
    with pytest.raises(ValidationError, match="verdict"):
        attempt_from_dict({k: v for k, v in data.items() if k != "verdict"})
