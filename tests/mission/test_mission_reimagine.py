"""Re-imagination in the closed loop: when it is made, what it replaces, its budget and its files;
and the imaginer over the real imagine stage, driven by the sim backends through the registry."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tadreamer.errors import ConfigError, ValidationError
from tadreamer.experiments.mission_bench import robot_for
from tadreamer.mission import MissionConfig, run_mission
from tadreamer.mission.files import write_iteration, write_result
from tadreamer.mission.reimagine import Reimagination, ReimaginationSpend, why_reimagine
from tadreamer.pipeline.mission import stage_imaginer
from tadreamer.sim.scenarios import get_scenario
from tadreamer.sim.scene import Box
from tadreamer.sim.world import SimImaginer, SimWorld
from tadreamer.types import Mode, Trajectory


def test_the_budget_is_a_mission_key_and_zero_turns_it_off():
    assert MissionConfig().max_reimaginations == 2
    assert MissionConfig.from_dict({"max_reimaginations": 0}).max_reimaginations == 0
    for bad, message in (
        (-1, "must be a number >= 0"),
        (1.5, "must be an integer"),
        ("2", "must be a number"),
    ):
        with pytest.raises(ConfigError, match=f"mission.max_reimaginations: {message}"):
            MissionConfig.from_dict({"max_reimaginations": bad})


def test_why_and_the_spend():
    assert why_reimagine(None, None) is None
    assert "cannot be planned" in why_reimagine("segment 0 is blocked", None)
    assert "calibration is voided (low-overlap)" in why_reimagine(None, "low-overlap")
    spend = ReimaginationSpend(1, initial_videos=3)
    assert spend.left == 1 and "off" in ReimaginationSpend(0).exhausted()
    spend = spend.plus(Reimagination(2, 4.0, np.zeros(3), "the calibration is voided (x)", 2, 1.5, "sim"))
    assert spend.left == 0 and spend.videos == 2 and spend.count == 1
    assert spend.exhausted() == "the re-imagination budget is spent (1 of max_reimaginations = 1)"
    d = spend.to_dict()
    assert (
        d["count"] == 1
        and d["videos"] == 2
        and d["seconds"] == 1.5
        and d["reasons"] == ["the calibration is voided (x)"]
    )


@pytest.fixture(scope="module")
def walled(tmp_path_factory):
    """red-box-1 with a floor-to-ceiling wall across the hall 1.3 m ahead, put there just after
    the first frame: the first imagination's route runs through it, the calibration against the
    wall is voided, and nothing gets past it (each new imagination runs into it too)."""
    sc = get_scenario("red-box-1")
    yaw = 0.3
    centre = (1.3 * math.cos(yaw), -1.0 + 1.3 * math.sin(yaw), 1.5)
    wall = Box(name="arrival/wall", center=centre, size=(0.3, 9.0, 3.0), yaw=yaw, color=(0.5, 0.5, 0.5))
    world = SimWorld(sc, 0, arrivals=((0.01, wall),))
    run = tmp_path_factory.mktemp("walled")
    result = run_mission(
        world,
        SimImaginer(sc, 0, world=world),
        sc.instruction,
        robot_for(sc),
        MissionConfig(max_reimaginations=2),
        on_iteration=lambda it: write_iteration(run, it),
    )
    write_result(run, result)
    return result, run


@pytest.mark.slow
def test_a_blocked_route_is_re_imagined_from_where_the_robot_stands(walled):
    result, _ = walled
    rounds = result.reimagination.rounds
    assert result.reimaginations == 2 and len(rounds) == 2
    assert "the calibration is voided" in rounds[0].reason
    assert "the route ahead cannot be planned" in rounds[1].reason
    made = [it for it in result.iterations if it.reimagination is not None]
    assert [it.stopped_by for it in made] == ["re-imagination", "re-imagination"]
    for r in rounds:  # a new route from the robot's frame, moved into world by its odometry pose
        assert r.error is None and r.route is not None and r.source == "sim" and r.videos == 1
        assert np.allclose(r.route.T_world_start[:3, 3], r.position, atol=1e-9)
        assert np.linalg.norm(r.position[:2] - np.array([0.0, -1.0])) > 0.1  # not the start
    assert np.allclose(result.T_world_start, rounds[-1].route.T_world_start)  # the last one is used
    after = result.iterations[made[0].index + 1]
    assert after.recalibration.how == "cold"  # the new imagination is calibrated afresh
    assert result.videos == 3


@pytest.mark.slow
def test_a_spent_budget_stops_the_mission_and_says_why(walled):
    result, run = walled
    assert result.decision.action == "stop" and result.decision.reason.startswith("no plan: ")
    assert result.decision.reason.endswith("the re-imagination budget is spent (2 of max_reimaginations = 2)")
    summary = json.loads((run / "mission" / "summary.json").read_text())
    assert summary["reimaginations"] == 2 and summary["videos"] == 3
    spend = summary["reimagination"]
    assert spend["count"] == 2 and spend["max"] == 2 and spend["videos"] == 2 and spend["seconds"] > 0
    assert len(spend["reasons"]) == 2 and len(spend["rounds"]) == 2
    last = len(result.iterations) - 1
    record = json.loads((run / "mission" / f"iter-{last}" / "iteration.json").read_text())
    assert record["reimaginations"]["count"] == 2 and record["reimagination"] is None
    made = next(it.index for it in result.iterations if it.reimagination is not None)
    first = json.loads((run / "mission" / f"iter-{made}" / "iteration.json").read_text())
    assert first["reimagination"]["reason"] == spend["reasons"][0] and first["reimaginations"]["count"] == 1


def _drive(world: SimWorld, metres: float) -> None:
    T = world.scenario.T_world_start
    heading, dt, speed = T[:3, 0], 0.05, 0.4
    t = np.arange(0.0, metres / speed + dt / 2, dt)
    p = T[:3, 3] + np.outer(t * speed, heading)
    v = np.tile(heading * speed, (len(t), 1))
    yaw = np.full(len(t), math.atan2(heading[1], heading[0]))
    world.execute(
        Trajectory(t, p, v, np.zeros_like(p), yaw, (Mode.GROUND,) * len(t), (None,) * len(t)), t[-1]
    )


@pytest.mark.slow
def test_the_imagine_stage_imaginer_runs_the_sim_backends_through_the_registry(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(
        '[mission]\n[mission.sim]\nscenario = "notice"\n'
        '[imagine]\ncandidates = 1\n[imagine.video]\nbackend = "sim"\n'
        "[imagine.sim]\nwidth = 48\nheight = 36\nfps = 4\n"
        '[reconstruct]\nbackend = "sim"\n'
    )
    imaginer = stage_imaginer(cfg, scenario="notice", out=tmp_path / "rounds")
    assert imaginer is not None and imaginer.simulated
    sc = get_scenario("notice")
    world = SimWorld(sc, 0)
    first = imaginer.imagine(world.observe(), sc.instruction)
    assert first.source == "sim" and first.videos == 1 and first.reconstruction.source == "sim"
    side = json.loads(next((tmp_path / "rounds" / "imagine-0").rglob("*.sim.json")).read_text())
    assert "start_pose" not in side["spec"]  # the first frame is the scenario's start
    _drive(world, 1.0)
    seen = world.observe()
    again = imaginer.imagine(seen, sc.instruction)
    folder = tmp_path / "rounds" / "imagine-1"
    assert (folder / "observation.png").is_file() and (folder / "imagine.json").is_file()
    side = json.loads(next(folder.rglob("*.sim.json")).read_text())
    T_start_body = np.asarray(side["spec"]["start_pose"]).reshape(4, 4)  # the odometry's motion
    assert T_start_body[0, 3] == pytest.approx(1.0, abs=0.05)
    assert again.source == "sim" and len(again.reconstruction) == len(first.reconstruction)
    assert not np.array_equal(again.reconstruction.depth, first.reconstruction.depth)


def test_a_file_without_imagine_backends_keeps_the_sim_imaginer_and_a_bad_one_names_its_key(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('[mission]\n[mission.sim]\nscenario = "notice"\n')
    assert stage_imaginer(cfg, scenario="notice") is None
    cfg.write_text('[mission]\n[imagine.video]\nbackend = "nope"\n')
    with pytest.raises(
        ConfigError, match=r"run\.toml: imagine\.video\.backend: unknown video backend 'nope'"
    ):
        stage_imaginer(cfg, scenario="notice")
    cfg.write_text('[mission]\n[imagine.video]\nbackend = "sim"\n[reconstruct]\nbackend = "sim"\n')
    imaginer = stage_imaginer(cfg, scenario="notice")  # the mission's scenario fills [imagine.sim]
    assert imaginer is not None and imaginer.simulated
    seen = SimWorld(get_scenario("notice"), 0).observe()
    blind = type(seen)(seen.stamp, seen.cloud, seen.T_world_body, seen.T_body_sensor, seen.state)
    with pytest.raises(ValidationError, match="no RGB frame"):
        imaginer.imagine(blind, "go")


def test_the_ros_node_builds_its_imaginer_with_the_same_factory(tmp_path):
    from tadreamer.cli.ros import _imaginers
    from tadreamer.mission.imagine_stage import StageImaginer

    cfg = tmp_path / "run.toml"
    cfg.write_text('[mission]\n[mission.sim]\nscenario = "notice"\n')
    imaginer_for, robot, label = _imaginers(cfg, "notice", 0)
    assert isinstance(imaginer_for(None), SimImaginer) and "sim imaginer" in label
    cfg.write_text('[mission]\n[imagine.video]\nbackend = "sim"\n[reconstruct]\nbackend = "sim"\n')
    imaginer_for, robot, label = _imaginers(cfg, "notice", 0)
    first, second = imaginer_for(tmp_path / "m1"), imaginer_for(tmp_path / "m2")
    assert isinstance(first, StageImaginer) and first.simulated and first.out == tmp_path / "m1"
    assert second is not first and second.video is first.video  # a fresh count, the same backends
    assert label == "the config's [imagine] backends (simulated)" and robot.radius == pytest.approx(0.2)
