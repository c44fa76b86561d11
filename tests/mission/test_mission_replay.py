"""The replay world over examples/make_sample_bag.py output, and `tadreamer mission --bag` end to end.

The sample bag is simulated with a known truth (the robot drives an arc, here at 0.9 m/s, while
turning at 0.2 rad/s; make_sample_bag returns the mounting and start pose), so the frames and the
recorded motion the replay hands the loop can be checked exactly. At 0.9 m/s the recorded robot
leaves the loop's commands within a second, as a recording that knows nothing of our plans does.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tadreamer.cli import app
from tadreamer.errors import InputFileError, ValidationError
from tadreamer.frames import M_START_CAM, make_transform
from tadreamer.io.bag_replay import BagRecording
from tadreamer.io.extract import ExtractOptions
from tadreamer.mission.replay import ReplayWorld
from tadreamer.types import Mode, Trajectory

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
S = 1_000_000_000
#: Poses between odometry samples (50 Hz) are interpolated linearly along the arc: micrometres off.
ARC = 1e-4


def _sample_module():
    spec = importlib.util.spec_from_file_location("make_sample_bag", ROOT / "examples" / "make_sample_bag.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    from tadreamer.sim import CameraConfig

    make = _sample_module()
    make.SPEED = 0.9  # faster than the example's 0.3 m/s (this module's copy only)
    path = tmp_path_factory.mktemp("bag") / "odin1.bag"
    truth = make.make_sample_bag(path, frames=30, camera=CameraConfig(96, 72, 80.0))
    return make, truth


def _true_body(make, truth, t: float) -> np.ndarray:
    """The camera centre (the loop's body) ``t`` s after the first image, from the bag's own model."""
    T_world_base0 = truth.T_world_start @ make_transform(M_START_CAM) @ np.linalg.inv(make.T_BASE_CAMERA)
    return (make.base_pose(T_world_base0, t) @ make.T_BASE_CAMERA)[:3, 3]


def _straight(length_s: float = 5.0) -> Trajectory:
    """A command the recorded robot never followed: 1 m/s along +y, in the air from 1 s on."""
    t = np.linspace(0.0, length_s, 51)
    p = np.stack([np.zeros_like(t), t, np.zeros_like(t)], axis=1)
    modes = tuple(Mode.GROUND if ti < 1.0 else Mode.AIR for ti in t)
    return Trajectory(t, p, np.zeros_like(p), np.zeros_like(p), np.zeros_like(t), modes, (None,) * len(t))


def test_the_replay_gives_the_recorded_clouds_and_motion_not_the_command(sample):
    make, truth = sample
    with BagRecording(truth.path) as recording:
        with pytest.raises(ValidationError, match="after its first observation"):
            ReplayWorld(recording).execute(_straight(), 1.0)
        world = ReplayWorld(recording)
        first = world.observe()
        # the first cloud (30 ms before the first image) at clock 0, its sensor pose from the
        # odometry and /tf_static: the LiDAR's true pose, as make_sample_bag drew it
        assert first.stamp == 0.0 and first.image is not None and first.image.shape == (72, 96, 3)
        np.testing.assert_allclose(first.T_world_sensor, truth.T_world_start @ truth.T_start_sensor, atol=ARC)
        np.testing.assert_allclose(first.state.position, _true_body(make, truth, -0.03), atol=ARC)
        assert len(first.cloud) > 100 and recording.source == "sim"
        # executing a command that goes elsewhere gives the recorded arc, at the replay clock
        done = world.execute(_straight(), 0.3)
        assert done.stopped is None and done.final.t == pytest.approx(0.3)
        assert done.t[0] > 0.0 and done.t[-1] == pytest.approx(0.3) and np.all(np.diff(done.t) > 0)
        for t, p in zip(done.t, done.position, strict=True):
            np.testing.assert_allclose(p, _true_body(make, truth, t - 0.03), atol=ARC)
        length = np.linalg.norm(np.diff(done.position, axis=0), axis=1).sum()
        assert length == pytest.approx(0.9 * (done.t[-1] - done.t[0]), rel=0.02)  # not the command's 1 m/s
        assert set(done.modes) == {Mode.GROUND}  # the command's mode at each time (no mode is recorded)
        # the next observation: the three clouds recorded since, merged in the newest one's frame
        seen = world.observe()
        assert seen.stamp == pytest.approx(0.3) and world.clouds_used == 4
        assert len(seen.cloud) > 2 * len(first.cloud)
        np.testing.assert_allclose(seen.state.position, done.final.position, atol=1e-9)
        # past the end of the recording the execution stops there and says so
        end = world.execute(_straight(10.0), 10.0)
        assert end.stopped is not None and "the recording ends at 2.93 s" in end.stopped
        assert end.final.t == pytest.approx(2.93) and end.modes[-1] is Mode.AIR
        np.testing.assert_allclose(end.final.position, _true_body(make, truth, 2.9), atol=ARC)


def test_a_bag_without_the_needed_topics_is_one_line_naming_them(sample, tmp_path):
    _, truth = sample
    renamed = ExtractOptions(odom_topic="/robot/odom")
    with pytest.raises(InputFileError) as err, BagRecording(truth.path, renamed):
        pass
    assert "odom topic '/robot/odom' is not in the bag" in str(err.value)
    assert "/odin1/odometry" in str(err.value)  # the topics there are
    bare = tmp_path / "bare.bag"
    from tadreamer.io.rosbag_writer import BagWriter

    with BagWriter(bare, "ros1") as bag:
        f = bag.factory
        cloud = {a: np.array([1.0, 2.0], np.float32) for a in "xyz"}
        bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", S, f.pointcloud2(cloud, S, "lidar"))
        rgb = np.zeros((4, 6, 3), np.uint8)
        bag.write("/odin1/image_undistort", "sensor_msgs/msg/Image", S, f.image(rgb, "rgb8", S, "camera"))
    with pytest.raises(InputFileError) as err, BagRecording(bare):
        pass
    message = str(err.value)
    assert "default odom topic '/odin1/odometry' is not in the bag" in message and "--odom-topic" in message
    assert "\n" not in message
    cfg = tmp_path / "run.toml"
    cfg.write_text('[mission]\n[mission.sim]\nscenario = "red-box-1"\n')
    result = CliRunner().invoke(app, ["mission", "--config", str(cfg), "--bag", str(bare), "--out",
                                      str(tmp_path / "out"), "-q"])  # fmt: skip
    assert result.exit_code != 0 and "Traceback" not in result.output
    assert "/odin1/odometry" in result.output and not (tmp_path / "out").exists()
    stray = CliRunner().invoke(app, ["mission", "--config", str(cfg), "--cloud-topic", "/x", "--out",
                                     str(tmp_path / "out")])  # fmt: skip
    assert stray.exit_code != 0 and "--cloud-topic applies to a replay only" in stray.output


def test_mission_bag_replans_over_the_recording_and_says_what_can_be_checked(sample, tmp_path):
    make, truth = sample
    cfg = tmp_path / "run.toml"
    cfg.write_text('[mission]\nhorizon_s = 1.0\ncheck_s = 0.5\nmax_iterations = 6\n'
                   '[mission.sim]\nscenario = "red-box-1"\n')  # fmt: skip
    out = tmp_path / "out"
    args = ["mission", "--config", str(cfg), "--bag", str(truth.path), "--out", str(out), "-q"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "no ground-truth verdict" in result.output and "the recording ends at 2.93 s" in result.output
    assert "a SIMULATED bag" in result.output  # the sample bag says so on /tadreamer/provenance
    summary = json.loads((out / "mission" / "summary.json").read_text())
    assert summary["reason"] == "the recording ends at 2.93 s" and summary["imagination_source"] == "sim"
    replay = summary["replay"]
    assert replay["verdict"] is None and replay["source"] == "sim" and replay["recording_ended"]
    assert replay["topics"]["odometry"] == "/odin1/odometry" and replay["replayed_s"] == pytest.approx(2.93)
    # it replanned at the later clouds: an iteration per second of recording, each after new returns
    assert summary["iterations"] >= 3 and replay["replans"] >= 2
    assert [p["t"] for p in replay["plans"]][:2] == [0.0, 1.0]
    executed = json.loads((out / "mission" / "executed.json").read_text())
    recorded = {round(s["t"], 6): s["position"] for s in executed["samples"]}
    for it in range(1, summary["iterations"]):
        record = json.loads((out / "mission" / f"iter-{it}" / "map.json").read_text())
        this = json.loads((out / "mission" / f"iter-{it}" / "iteration.json").read_text())
        # (a re-imagination, e.g. the goal refinement near the goal, executes nothing: its map
        # update is the frame it imagined from, the recording's cloud the last iteration added)
        assert record["new_voxels"] > 0 or this["stopped_by"] == "re-imagination"
        # the robot left the command: the loop planned from where it was recorded, not from the command
        start = json.loads((out / "mission" / f"iter-{it}" / "iteration.json").read_text())
        assert start["brake_s"] == 0.0
        np.testing.assert_allclose(start["position"], recorded[round(start["t"], 6)], atol=1e-9)
    for plan in replay["plans"]:
        gap = np.linalg.norm(np.subtract(plan["end"], plan["goal"]))
        assert plan["end_to_goal_m"] == pytest.approx(gap)
    assert replay["last_plan_end_to_goal_m"] == replay["plans"][-1]["end_to_goal_m"]
    assert replay["plans"][0]["goal_bound_m"] > 0  # the cold calibration states its bound
    # executed.json is the recorded motion (the arc), not the plans
    for s in executed["samples"][:: max(1, len(executed["samples"]) // 10)]:
        np.testing.assert_allclose(s["position"], _true_body(make, truth, s["t"] - 0.03), atol=ARC)
    assert not (out / "mission" / "truth.json").exists()
    page = (out / "report.html").read_text()  # the report's mission section, with no verdict
    assert "report: " + str(out / "report.html") in result.output.replace("\n", "") and "<h2" in page
    assert json.loads((out / "observation" / "frames.json").read_text())["width"] == 96
    again = CliRunner().invoke(app, args)
    assert again.exit_code != 0 and "--force" in again.output  # nothing is replaced without --force


def test_a_stop_asked_for_ends_the_mission_at_the_next_decision_point(sample):
    from tadreamer.experiments.mission_bench import robot_for
    from tadreamer.mission import MissionConfig, run_mission
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.world import SimImaginer

    _, truth = sample
    sc = get_scenario("red-box-1")
    asked: list[str | None] = [None, "cancelled"]  # before the first execution: go; when deciding: stop

    def stop() -> str | None:
        return asked.pop(0) if asked else "asked too often"

    with BagRecording(truth.path) as recording:
        world = ReplayWorld(recording)
        config = MissionConfig(horizon_s=1.0, check_s=0.5, max_iterations=5)
        result = run_mission(world, SimImaginer(sc, 0), sc.instruction, robot_for(sc), config, stop=stop)
    assert result.decision.action == "stop" and result.decision.reason == "cancelled" and not asked
    assert len(result.iterations) == 1 and result.iterations[0].until == pytest.approx(1.0)  # it ran to there
    assert world.replayed_s == pytest.approx(1.0)
