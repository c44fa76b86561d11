"""The robot a bag replay and the ROS node plan for: the scenario's, with stated default tracking
bounds (the simulated world's: a plan that keeps only the radius lets a body that strays touch what
it passes) and the run config's ``[plan.robot]`` over it key by key; a bad key is one error naming
the file and the key."""

from __future__ import annotations

import pytest

from tadreamer.cli.replay import DEFAULT_TRACKING_M, config_robot
from tadreamer.errors import ConfigError
from tadreamer.experiments.mission_bench import robot_for
from tadreamer.sim.scenarios import get_scenario
from tadreamer.sim.world import SimWorldConfig


def _config(tmp_path, text: str = ""):
    path = tmp_path / "run.toml"
    path.write_text('[mission]\nloop = "closed"\n[mission.sim]\nscenario = "red-box-1"\n' + text)
    return path


def test_the_default_tracking_bounds_are_the_simulated_worlds_and_a_world_states_its_own(tmp_path):
    sc = get_scenario("red-box-1")
    world = SimWorldConfig()  # the bounds every mission benchmark ran with
    assert (
        DEFAULT_TRACKING_M
        == {"ground": world.lateral_error_m, "air": world.air_error_m}
        == {
            "ground": 0.05,
            "air": 0.08,
        }
    )
    with_world = robot_for(sc, SimWorldConfig(lateral_error_m=0.02, air_error_m=0.03))
    assert (with_world.ground.tracking_error, with_world.air.tracking_error) == (0.02, 0.03)
    assert with_world.radius == config_robot(_config(tmp_path), sc).radius == sc.robot_radius


def test_the_replay_and_the_node_take_the_run_configs_plan_robot_over_the_default(tmp_path):
    sc = get_scenario("red-box-1")
    plain = config_robot(_config(tmp_path), sc)
    assert (plain.ground.tracking_error, plain.air.tracking_error) == (0.05, 0.08)
    mine = config_robot(
        _config(
            tmp_path, "[plan.robot.ground]\ntracking_error = 0.03\n[plan.robot.air]\ntracking_error = 0.1\n"
        ),
        sc,
    )
    assert (mine.ground.tracking_error, mine.air.tracking_error) == (0.03, 0.1)
    assert mine.radius == plain.radius == sc.robot_radius and mine.ride_height == plain.ride_height
    (tmp_path / "robot.toml").write_text("radius = 0.3\n[ground]\ntracking_error = 0.0\n")
    from_file = config_robot(_config(tmp_path, '[plan]\nrobot = "robot.toml"\n'), sc)
    assert (from_file.radius, from_file.ground.tracking_error, from_file.air.tracking_error) == (
        0.3,
        0.0,
        0.08,
    )


def test_the_node_and_the_replay_plan_with_those_bounds(tmp_path):
    from types import SimpleNamespace

    from tadreamer.cli.replay import replay_imagination
    from tadreamer.cli.ros import _imaginers

    config = _config(tmp_path, "[plan.robot.air]\ntracking_error = 0.12\n")
    replay = replay_imagination(config, SimpleNamespace(scenario="red-box-1", seed=0))
    _, node_robot, _ = _imaginers(config, "red-box-1", 0)
    for robot in (replay.robot, node_robot):
        assert (robot.ground.tracking_error, robot.air.tracking_error) == (0.05, 0.12)


def test_a_bad_plan_robot_key_is_one_error_naming_the_file_and_the_key(tmp_path):
    sc = get_scenario("red-box-1")
    with pytest.raises(ConfigError, match=r"plan\.robot\.ground\.tracking_eror") as bad:
        config_robot(_config(tmp_path, "[plan.robot.ground]\ntracking_eror = 0.03\n"), sc)
    assert str(bad.value).startswith(str(tmp_path / "run.toml")) and "\n" not in str(bad.value)
    with pytest.raises(ConfigError, match=r"plan\.robot\.air\.tracking_error"):
        config_robot(_config(tmp_path, "[plan.robot.air]\ntracking_error = -1\n"), sc)
    with pytest.raises(ConfigError, match=r"plan\.robot: must be a path or a table"):
        config_robot(_config(tmp_path, "[plan]\nrobot = 3\n"), sc)
