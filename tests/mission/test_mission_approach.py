"""Goal refinement (mission.approach): when it is due, its config key, and that a refinement that
fails or whose calibration is voided keeps the goal and route from before it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import tadreamer.mission.loop as loop_module
from tadreamer.calibration_record import CalibrationWarning, WarningCode
from tadreamer.errors import ConfigError, TadreamerError
from tadreamer.experiments.mission_bench import robot_for, simulated_mission
from tadreamer.mission import MissionConfig, run_mission
from tadreamer.mission.approach import REFINE_FRAMES, REFINE_REASON, Fallback, Refinement, refine_due
from tadreamer.mission.measured_map import MeasuredMap
from tadreamer.mission.reimagine import Reimagination, ReimaginationSpend
from tadreamer.sim.scenarios import get_scenario
from tadreamer.sim.world import SimImaginer, SimWorld

GOAL = np.array([10.0, 0.0, 1.0])
START = np.zeros(3)


def _due(position, *, spend=None, refine_m=3.0, imagined_from=START, arrived=False, left=30, same=True):
    return refine_due(
        refine_m=refine_m,
        position=np.asarray(position, dtype=float),
        goal=GOAL,
        imagined_from=np.asarray(imagined_from, dtype=float),
        spend=spend or ReimaginationSpend(2),
        arrived=arrived,
        iterations_left=left,
        same_mode=same,
    )


def _round(reason: str) -> Reimagination:
    return Reimagination(3, 10.0, np.zeros(3), reason, 1, 0.5, "sim")


def test_due_within_the_distance_of_the_goal_and_on_arrival():
    assert not _due([5.0, 0.0, 1.0])  # 5 m away
    assert _due([7.5, 0.5, 1.0]) and _due([7.0, 0.0, 5.0])  # x-y within 3 m (the height ignored)
    assert not _due([6.9, 0.0, 1.0])
    assert _due([6.0, 0.0, 1.0], arrived=True)  # arrived at a goal before the band: due too


def test_not_due_when_off_made_already_out_of_budget_or_imagined_from_close_by():
    assert not _due([8.0, 0.0, 1.0], refine_m=0.0) and not _due([10.0, 0.0, 1.0], refine_m=0.0, arrived=True)
    once = ReimaginationSpend(2).plus(_round(REFINE_REASON))
    assert not _due([8.0, 0.0, 1.0], spend=once) and not _due([9.9, 0.0, 1.0], spend=once, arrived=True)
    other = ReimaginationSpend(2).plus(_round("the calibration is voided (low-overlap)"))
    assert _due([8.0, 0.0, 1.0], spend=other)  # another reason's round does not count as one
    assert not _due([8.0, 0.0, 1.0], spend=other.plus(_round("x")))  # the budget is spent
    assert not _due([8.0, 0.0, 1.0], spend=ReimaginationSpend(0))
    assert not _due([8.0, 0.0, 1.0], imagined_from=[8.5, 0.0, 1.0])  # this route is from close by
    assert not _due([9.9, 0.0, 1.0], imagined_from=[7.5, 0.0, 1.0], arrived=True)
    assert _due([8.0, 0.0, 1.0], left=2) and not _due([8.0, 0.0, 1.0], left=1)  # the round + a plan
    assert not _due([9.9, 0.0, 1.0], arrived=True, left=1)  # a reached goal is not traded for a limit
    assert not _due([8.0, 0.0, 1.0], same=False)  # flying to a ground stop: not before the landing
    assert not _due([11.0, 1.0, 1.0]) and _due([10.4, 1.0, 1.0])  # 1 m past the goal; 0.4 m past it


def test_refinement_state_through_a_round_its_calibration_and_a_new_route():
    fallback = Fallback(None, np.eye(4), None, None, 1.0, None, 3, np.zeros((0, 3)))  # type: ignore[arg-type]
    start = Refinement(3.0)
    assert not start.holds_goal and not start.arrived
    pts = np.array([[0.0, 0.0, 0.0]])
    measured, _ = MeasuredMap.empty(0.05, 10_000).add(pts, np.zeros(3))
    for k in range(1, 6):  # five frames, one point each
        measured, _ = measured.add(np.array([[float(k), 0.0, 0.0]]), np.zeros(3))
    assert len(start.support(measured)) == 6  # no refinement: the whole map
    made = start.arrive().made(fallback)
    assert made.replaced is fallback and made.holds_goal and not made.arrived
    assert len(made.support(measured)) == REFINE_FRAMES  # the refined route: the last frames
    kept, back = made.calibrated(voided=False)
    assert back is None and kept.refined and kept.holds_goal and kept.replaced is None
    assert kept.calibrated(voided=True) == (kept, None)  # a later voided warm step puts nothing back
    undone, back = made.calibrated(voided=True)
    assert back is fallback and not undone.holds_goal  # the old route goes back
    assert not kept.rerouted().holds_goal  # another round's new route is no refinement's
    failed, was = made.failed()
    assert was and failed.replaced is None and not failed.holds_goal
    assert start.failed() == (start, False)
    assert start.arrive().arrived and not start.arrive().passed().arrived
    assert start.arrive().due(  # the arrival it holds counts, the given one wins
        position=np.array([6.0, 0.0, 1.0]),
        goal=GOAL,
        imagined_from=START,
        spend=ReimaginationSpend(2),
        iterations_left=30,
    )
    assert not start.due(
        position=np.array([6.0, 0.0, 1.0]),
        goal=GOAL,
        imagined_from=START,
        spend=ReimaginationSpend(2),
        iterations_left=30,
    )
    assert not Refinement(0.0).due(
        position=np.array([9.0, 0.0, 1.0]),
        goal=GOAL,
        imagined_from=START,
        spend=ReimaginationSpend(2),
        iterations_left=30,
        arrived=True,
    )


def test_the_config_key_defaults_validates_and_turns_off_with_zero():
    assert MissionConfig().refine_goal_m == 3.0
    assert MissionConfig.from_dict({"refine_goal_m": 0}).refine_goal_m == 0.0
    bad_values = ((-1.0, "must be a number >= 0"), ("near", "must be a number"), (True, "must be a number"))
    for bad, message in bad_values:
        with pytest.raises(ConfigError, match=f"mission.refine_goal_m: {message}"):
            MissionConfig.from_dict({"refine_goal_m": bad})


# --------------------------------------------------------------------------- in the loop (slow)


@pytest.fixture(scope="module")
def red_box_1_9():
    """red-box-1 seed 9: without the refinement the closed loop stops at its calibrated goal 0.53 m
    from the true one (notice seed 0, 0.89 m before, now re-imagines near its goal for a landing
    cell and succeeds without it)."""
    return {m: simulated_mission("red-box-1", 9, MissionConfig(refine_goal_m=m)) for m in (0.0, 3.0)}


@pytest.mark.slow
def test_the_refinement_turns_a_miss_at_the_calibrated_goal_into_a_success(red_box_1_9):
    plain, plain_checks, plain_error = red_box_1_9[0.0]
    assert plain.reached and not plain_checks["reached"] and plain_error > 0.5  # at its goal, a miss
    result, checks, error = red_box_1_9[3.0]
    assert all(checks.values()) and result.reached and error < 0.3
    (round_,) = result.reimagination.rounds
    assert round_.reason == REFINE_REASON and round_.error is None and result.videos == 2
    true_goal = get_scenario("red-box-1").route.positions[-1]
    assert np.hypot(*(result.goal - true_goal)[:2]) < 0.3 < np.hypot(*(plain.goal - true_goal)[:2])
    assert np.allclose(result.T_world_start[:3, 3], round_.position)  # the route imagined from close by
    made = next(it.index for it in result.iterations if it.reimagination is not None)
    assert result.iterations[made].stopped_by == "re-imagination"
    assert result.iterations[made + 1].recalibration.how == "cold"
    assert result.summary()["reimagination"]["reasons"] == [REFINE_REASON]


class _FailingRounds:
    """The sim imaginer, with every round after the first failing as a backend would."""

    def __init__(self, inner: SimImaginer) -> None:
        self.inner = inner

    def imagine(self, observation, instruction):
        if self.inner.rounds:
            raise TadreamerError("the video service said no")
        return self.inner.imagine(observation, instruction)


def _mission(scenario: str, seed: int, imaginer=None):
    sc = get_scenario(scenario)
    world = SimWorld(sc, seed)
    sim = SimImaginer(sc, seed, world=world)
    imaginer = imaginer(sim) if imaginer else sim
    return run_mission(world, imaginer, sc.instruction, robot_for(sc), MissionConfig()), world


@pytest.mark.slow
def test_a_failed_refinement_keeps_the_goal_and_the_mission_goes_on(red_box_1_9):
    plain = red_box_1_9[0.0][0]
    result, _ = _mission("red-box-1", 9, _FailingRounds)
    (round_,) = result.reimagination.rounds
    assert round_.reason == REFINE_REASON and round_.error == "the video service said no"
    notes = [n for it in result.iterations for n in it.warnings]
    assert "the goal refinement failed; the goal and route from before it are kept" in notes
    assert result.reached and np.allclose(result.T_world_start, plain.T_world_start)  # the first route
    assert np.linalg.norm(result.goal - plain.goal) < 0.1


@pytest.mark.slow
def test_a_voided_refinement_calibration_puts_the_old_route_back(monkeypatch, red_box_1_9):
    plain = red_box_1_9[0.0][0]
    real = loop_module.recalibrate
    first: list[np.ndarray] = []

    def voiding(imagined, *args, **kwargs):  # any calibration of another imagination is voided
        first.append(imagined) if not first else None
        recal = real(imagined, *args, **kwargs)
        if imagined is first[0]:
            return recal
        bad = CalibrationWarning(WarningCode.IMPLAUSIBLE_POSE, "a test voids it")
        return dataclasses.replace(recal, calibration=dataclasses.replace(recal.calibration, warnings=(bad,)))

    monkeypatch.setattr(loop_module, "recalibrate", voiding)
    result, _ = _mission("red-box-1", 9)
    (round_,) = result.reimagination.rounds
    assert round_.reason == REFINE_REASON and round_.error is None
    notes = [n for it in result.iterations for n in it.warnings]
    assert any(n.startswith("the goal refinement's calibration is voided (implausible-pose") for n in notes)
    assert result.reached and result.reimaginations == 1  # no second round for the voided calibration
    assert np.allclose(result.T_world_start, plain.T_world_start)  # the first route again
    assert np.linalg.norm(result.goal - plain.goal) < 0.1
