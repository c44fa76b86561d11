"""The ground-truth verdict's pieces: which observation is simulated, the words a verdict reads as,
and a failure cut to one terminal line."""

from __future__ import annotations

import json

from tadreamer.cli.outcome import short_reason
from tadreamer.experiments.verdict import describe, judge_sim_run, sim_judge, sim_scenario, verdict_status


def test_only_a_simulated_observation_gets_a_judge(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    assert sim_judge(real) is None and sim_judge(None) is None and sim_scenario(real) is None
    (real / "scenario.json").write_text(json.dumps({"name": "kfc"}))  # no "source": "sim"
    assert sim_judge(real) is None
    sim = tmp_path / "sim"
    sim.mkdir()
    (sim / "scenario.json").write_text(json.dumps({"source": "sim", "name": "kfc"}))
    assert sim_scenario(sim) == "kfc" and sim_judge(sim) is judge_sim_run


def test_a_run_that_planned_nothing_has_not_reached(tmp_path):
    (tmp_path / "observation").mkdir()
    (tmp_path / "observation" / "scenario.json").write_text(json.dumps({"source": "sim", "name": "notice"}))
    verdict = judge_sim_run(tmp_path)
    assert verdict["reached"] is False and verdict["goal_error_m"] is None and verdict["success"] is False
    assert {"reached", "collision_free", "modes", "goal_error_m"} <= set(verdict)
    assert verdict_status(verdict) == "nothing planned"


def test_the_status_follows_the_first_failed_check():
    ok = {"reached": True, "collision_free": True, "modes": True, "goal_error_m": 0.3, "success": True}
    assert verdict_status(ok) == "reached" and describe(ok).startswith("goal reached: the end is 0.30 m")
    missed = {**ok, "reached": False, "goal_error_m": 2.46, "success": False}
    assert verdict_status(missed) == "missed" and "goal MISSED" in describe(missed)
    assert verdict_status({**ok, "collision_free": False, "success": False}) == "collides"
    wrong = {**ok, "modes": False, "planned_modes": ["ground"], "expected_modes": ["ground", "air"]}
    assert verdict_status(wrong) == "wrong modes" and "ground→air was expected" in describe(wrong)


def test_a_long_reason_is_cut_to_one_line_at_its_head():
    reason = (
        "no candidate video could be grounded and planned (3 tried; the last, round-1/candidate-4: "
        "segment 0 (ground, waypoints 8→9) is blocked: " + "x" * 600 + ")"
    )
    assert short_reason(reason, 80) == "no candidate video could be grounded and planned …"
    assert short_reason("short", 80) == "short"
    assert len(short_reason("y" * 500, 80)) <= 80
