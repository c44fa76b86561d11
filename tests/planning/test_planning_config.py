from __future__ import annotations

import pytest

from tadreamer.errors import ConfigError
from tadreamer.planning.config import (
    FallbackRound,
    PlannerOptions,
    RobotConfig,
    StoppingCriteria,
    load_robot_config,
    robot_config_from_dict,
)
from tadreamer.planning.fitting import optimisation_rounds


def test_stopping_defaults_are_the_documented_ones():
    s = StoppingCriteria()
    assert (s.max_iterations, s.gradient_tolerance, s.relative_cost_tolerance, s.memory) == (
        50,
        1e-4,
        1e-5,
        10,
    )


def test_default_power_ratio_is_seven():
    r = RobotConfig()
    assert r.power.air / r.power.ground == pytest.approx(7.0)
    assert r.takeoff_height == r.air.min_flight_height


def test_toml_overrides_and_to_dict_lists_every_parameter(tmp_path):
    p = tmp_path / "robot.toml"
    p.write_text(
        "radius = 0.25\nride_height = 0.15\n[air]\nmax_speed = 3\n[planner.weights]\nclearance = 50\n"
    )
    r = load_robot_config(p)
    assert r.radius == 0.25 and r.air.max_speed == 3.0 and r.planner.weights.clearance == 50.0
    d = r.to_dict()
    assert d["radius"] == 0.25 and d["ride_height"] == 0.15
    assert d["ground"]["max_curvature"] == RobotConfig().ground.max_curvature
    assert "stopping" in d["planner"]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("radus = 0.3\n", r"radus: unknown key"),
        ("[air]\nmax_speed = -1\n", r"air.max_speed: must be > 0"),
        ("radius = 'big'\n", r"radius: must be a number"),
        ("[planner.stopping]\nmax_iterations = 2.5\n", r"must be an integer"),
        ("radius = \n", r"invalid TOML"),
        ("[planner]\ncurvature_margin = 1.2\n", r"planner.curvature_margin: must be <= 1"),
        ("[planner]\nyaw_rate_margin = 0\n", r"planner.yaw_rate_margin: must be > 0"),
        ("[planner.fallback]\nclearance_factor = 0.5\n", r"planner.fallback.clearance_factor: must be >= 1"),
        ("[planner.fallback]\niterations_factor = 1.5\n", r"must be an integer"),
        ("[planner.fallback]\nsteps = 2\n", r"planner.fallback.steps: unknown key"),
    ],
)
def test_bad_toml_names_file_and_key(tmp_path, text, match):
    p = tmp_path / "robot.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_robot_config(p)
    assert str(p) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_robot_config(tmp_path / "none.toml")


def test_fallback_and_margin_defaults_are_the_documented_ones():
    fb, opts = FallbackRound(), PlannerOptions()
    assert (fb.clearance_factor, fb.curvature_factor, fb.iterations_factor) == (10.0, 20.0, 4)
    assert (opts.curvature_margin, opts.yaw_rate_margin) == (0.95, 0.95)
    d = RobotConfig().to_dict()["planner"]
    assert d["fallback"] == {"clearance_factor": 10.0, "curvature_factor": 20.0, "iterations_factor": 4}
    assert d["curvature_margin"] == 0.95 and d["yaw_rate_margin"] == 0.95


def test_optimisation_rounds_follow_the_fallback_options(tmp_path):
    (first_w, first_s), (second_w, second_s) = optimisation_rounds(RobotConfig())
    w, s = RobotConfig().planner.weights, RobotConfig().planner.stopping
    assert first_w == w and first_s == s
    assert (second_w.clearance, second_w.curvature) == (10 * w.clearance, 20 * w.curvature)
    assert second_s.max_iterations == 4 * s.max_iterations
    assert (second_w.smoothness, second_w.terrain) == (w.smoothness, w.terrain)
    p = tmp_path / "robot.toml"
    p.write_text("[planner.fallback]\nclearance_factor = 2\ncurvature_factor = 3\niterations_factor = 1\n")
    (_, _), (w2, s2) = optimisation_rounds(load_robot_config(p))
    assert (w2.clearance, w2.curvature) == (2 * w.clearance, 3 * w.curvature)
    assert s2.max_iterations == s.max_iterations


def test_every_parameter_round_trips_through_the_saved_dict():
    options = PlannerOptions(curvature_margin=0.9, fallback=FallbackRound(iterations_factor=2))
    robot = RobotConfig(planner=options)
    assert robot_config_from_dict(robot.to_dict()) == robot
