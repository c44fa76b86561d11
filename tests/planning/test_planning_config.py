from __future__ import annotations

import pytest

from tadreamer.errors import ConfigError
from tadreamer.planning.config import RobotConfig, StoppingCriteria, load_robot_config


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
        ("radus = 0.3\n", r"unknown key 'radus'"),
        ("[air]\nmax_speed = -1\n", r"'air.max_speed' must be > 0"),
        ("radius = 'big'\n", r"'radius' must be a number"),
        ("[planner.stopping]\nmax_iterations = 2.5\n", r"must be an integer"),
        ("radius = \n", r"invalid TOML"),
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
