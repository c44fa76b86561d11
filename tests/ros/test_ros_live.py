"""`tadreamer ros` against a real roscore: a sample bag played with `rosbag play`, the sim backends.

Skipped when Debian's ROS 1 is not installed; with TADREAMER_REQUIRE_ROS=1 (CI, once .ci/run has
installed it) a missing ROS is a failure. The bag is played in two parts: the first second (the
mission starts and publishes its first Path), then the rest (its clouds grow the map and the next
iteration replans). Bounded: every wait has a deadline.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tadreamer.frames import make_transform, rotation_from_yaw

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore:notifyAll:DeprecationWarning")]

REQUIRE_ENV = "TADREAMER_REQUIRE_ROS"
ROOT = Path(__file__).resolve().parents[2]
#: map → odom in the test: a yaw and an offset, so a Path in the wrong frame is metres off.
T_MAP_ODOM = make_transform(rotation_from_yaw(math.pi / 2), [10.0, -5.0, 0.0])
#: The odometry on another topic, in the bag's playback and the node alike (remapping works).
REMAP = "/odin1/odometry:=/robot/odometry"


def _ros_missing() -> str | None:
    for tool in ("roscore", "rosbag"):
        if shutil.which(tool) is None:
            return f"`{tool}` is not on PATH"
    try:
        from tadreamer.ros.node import import_rospy

        import_rospy()
        import nav_msgs.msg  # noqa: F401
        import tf2_msgs.msg  # noqa: F401
        import visualization_msgs.msg  # noqa: F401
    except ImportError as exc:
        return str(exc)
    return None


@pytest.fixture(scope="module")
def ros() -> Iterator[None]:
    """ROS 1 is there (else skip, or fail under TADREAMER_REQUIRE_ROS=1); Debian's dist-packages,
    which import_rospy may append to sys.path, leave it again after this module's tests."""
    path = list(sys.path)
    missing = _ros_missing()
    if missing:
        sys.path[:] = path
        why = f"ROS 1 is not installed ({missing}); see docs/ros.md"
        if os.environ.get(REQUIRE_ENV, "").strip() == "1":
            pytest.fail(f"{why}; {REQUIRE_ENV}=1 makes this a failure", pytrace=False)
        pytest.skip(why)
    yield
    sys.path[:] = path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(what: str, ok: Callable[[], bool], seconds: float, alive: Callable[[], None] | None = None) -> None:
    deadline = time.monotonic() + seconds
    while not ok():
        if alive is not None:
            alive()
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {seconds:g} s waiting for {what}")
        time.sleep(0.1)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


@pytest.fixture(scope="module")
def master(ros, tmp_path_factory) -> Iterator[str]:
    """One roscore for the module's tests: rospy joins one master per process (init_node once)."""
    home = tmp_path_factory.mktemp("roscore")
    port = _free_port()
    uri = f"http://127.0.0.1:{port}"
    with pytest.MonkeyPatch.context() as monkeypatch:
        for key, value in {"ROS_MASTER_URI": uri, "ROS_HOSTNAME": "127.0.0.1", "ROS_HOME": str(home / "ros"),
                           "ROS_LOG_DIR": str(home / "ros" / "log")}.items():  # fmt: skip
            monkeypatch.setenv(key, value)
        log = open(home / "roscore.log", "w")  # noqa: SIM115
        core = subprocess.Popen(["roscore", "-p", str(port)], stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)  # fmt: skip
        proxy = xmlrpc.client.ServerProxy(uri)

        def up() -> bool:  # the master answers, and holds /use_sim_time (a half-started one may refuse)
            try:
                proxy.setParam("/test", "/use_sim_time", True)
                return proxy.getParam("/test", "/use_sim_time")[0] == 1
            except (OSError, xmlrpc.client.Error):
                return False

        try:
            _wait("roscore", up, 60)
            yield uri
        finally:
            _stop(core)
            log.close()


def _sample_bag(path: Path):
    spec = importlib.util.spec_from_file_location("make_sample_bag", ROOT / "examples" / "make_sample_bag.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    from tadreamer.sim import CameraConfig

    return module.make_sample_bag(path, frames=30, camera=CameraConfig(96, 72, 80.0))


def _publish_map_to_odom():
    """Latch T_MAP_ODOM on /tf_static (the publisher is returned: it must stay alive)."""
    import rospy
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from tadreamer.frames import quaternion_from_rotation

    tf_static = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
    edge = TransformStamped()
    edge.header.frame_id, edge.child_frame_id = "map", "odom"
    tr = edge.transform
    tr.translation.x, tr.translation.y, tr.translation.z = T_MAP_ODOM[:3, 3]
    tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = quaternion_from_rotation(T_MAP_ODOM[:3, :3])
    tf_static.publish(TFMessage(transforms=[edge]))
    return tf_static


@dataclass
class LiveNode:
    """A `tadreamer ros` node under test, waiting for an instruction, and what it has published."""

    sample: Any
    node: subprocess.Popen
    log: Path
    remap: tuple[str, ...]
    paths: list[tuple[float, Any]] = field(default_factory=list)
    modes: list[list[str]] = field(default_factory=list)
    status: list[tuple[float, dict]] = field(default_factory=list)
    plays: list[subprocess.Popen] = field(default_factory=list)
    instruction: Any = None
    tf_static: Any = None  # kept alive: it latches

    def alive(self) -> None:
        if self.node.poll() is not None:
            raise AssertionError(f"the node exited ({self.node.returncode}): {self.log.read_text()}")

    def play(self, *args: str) -> subprocess.Popen:
        """`rosbag play` of the sample bag (its clock, the node's remappings), stopped at the end."""
        cmd = ["rosbag", "play", "--clock", "-q", *args, str(self.sample.path), *self.remap]
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)
        self.plays.append(p)
        return p


@contextlib.contextmanager
def live_node(tmp_path: Path, *, max_iterations: int, args: tuple[str, ...], remap: tuple[str, ...] = ()
              ) -> Iterator[LiveNode]:  # fmt: skip
    """The sample bag, a run config, the node started with ``args`` and ``remap`` (the bag's
    playback gets ``remap`` too), map → odom latched, and the node seen waiting for an instruction
    on a latched publisher; everything stopped and unregistered at the end."""
    import rospy
    from nav_msgs.msg import Path as PathMsg
    from std_msgs.msg import String

    sample = _sample_bag(tmp_path / "odin1.bag")
    config = tmp_path / "run.toml"
    config.write_text(f'[mission]\nhorizon_s = 1.0\ncheck_s = 0.5\nmax_iterations = {max_iterations}\n'
                      '[mission.sim]\nscenario = "red-box-1"\n')  # fmt: skip
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    node_log = open(tmp_path / "node.log", "w")  # noqa: SIM115
    command = [sys.executable, "-m", "tadreamer", "ros", "--config", str(config), "_execute_timeout_s:=2"]
    node = subprocess.Popen([*command, *remap, *args], stdout=node_log, stderr=subprocess.STDOUT, env=env,
                            start_new_session=True)  # fmt: skip
    live = LiveNode(sample, node, tmp_path / "node.log", remap)
    try:
        rospy.init_node("tadreamer_test", anonymous=True, disable_signals=True)
        rospy.Subscriber("/tadreamer/path", PathMsg, lambda m: live.paths.append((time.monotonic(), m)))
        rospy.Subscriber("/tadreamer/modes", String, lambda m: live.modes.append(json.loads(m.data)))
        rospy.Subscriber(
            "/tadreamer/status", String, lambda m: live.status.append((time.monotonic(), json.loads(m.data)))
        )
        live.tf_static = _publish_map_to_odom()

        def waiting() -> bool:
            return any(s["stage"] == "waiting for an instruction" for _, s in live.status)

        _wait("the node's status", waiting, 120, live.alive)
        live.instruction = rospy.Publisher("/tadreamer/instruction", String, queue_size=1, latch=True)
        _wait("the node to subscribe", lambda: live.instruction.get_num_connections() > 0, 30, live.alive)
        yield live
    finally:
        for p in live.plays:
            _stop(p)
        _stop(node)
        node_log.close()
        if live.instruction is not None:  # the tests share one roscore and one rospy client: a latched
            live.instruction.unregister()  # instruction left here would start the next test's node at once


def test_the_node_plans_on_a_played_bag_replans_on_later_clouds_and_stops_on_sigint(master, tmp_path):
    from std_msgs.msg import String

    with live_node(tmp_path, max_iterations=3, args=("--out", str(tmp_path / "out")), remap=(REMAP,)) as live:
        sample, node, paths, modes, status = live.sample, live.node, live.paths, live.modes, live.status
        assert sample.path.read_bytes()[:13] == b"#ROSBAG V2.0\n"  # ROS 1, as rosbag plays it
        live.instruction.publish(String(data=sample.instruction))
        _wait("the mission to start", lambda: any(s["stage"] == "started" for _, s in status), 30, live.alive)
        first = live.play("-u", "1.0")
        _wait("the first Path", lambda: len(paths) >= 1, 400, live.alive)
        first.wait(30)
        _, path = paths[0]
        assert path.header.frame_id == "map" and all(p.header.frame_id == "map" for p in path.poses)
        assert len(path.poses) >= 2
        _wait("the modes of the first Path", lambda: len(modes) >= 1, 10, live.alive)
        assert len(modes[0]) == len(path.poses) and set(modes[0]) <= {"ground", "air"}
        stamps = [p.header.stamp.to_nsec() for p in path.poses]
        assert stamps == sorted(stamps) and stamps[0] == path.header.stamp.to_nsec()
        assert abs(stamps[0] / 1e9 - 1_717_171_717) < 1.5  # the bag's clock, not the wall's
        start = np.array(
            [path.poses[0].pose.position.x, path.poses[0].pose.position.y, path.poses[0].pose.position.z]
        )
        expected = (T_MAP_ODOM @ np.append(sample.T_world_start[:3, 3], 1.0))[:3]  # odom is the sim world
        assert np.linalg.norm(start - expected) < 0.6, (start, expected)  # the robot moved ≤ 0.3 m by then
        # the rest of the bag: later clouds end iteration 0, and iteration 1 replans on them
        live.play("-s", "1.0")

        def replanned() -> bool:
            done = [t for t, s in status if s["stage"] == "iteration" and s["iteration"] == 0]
            return bool(done) and any(t > done[0] for t, _ in paths)

        _wait("a replan after later clouds", replanned, 400, live.alive)
        t0 = next(t for t, s in status if s["stage"] == "iteration" and s["iteration"] == 0)
        later = next(m for t, m in paths if t > t0)
        assert later.header.frame_id == "map"
        assert later.header.stamp.to_nsec() > path.header.stamp.to_nsec()
        last_cloud = max(s["last_cloud_stamp"] or 0 for _, s in status)
        assert last_cloud > 1_717_171_716.8 + 1.0  # a cloud from the second part was used
        _wait("the modes of the replan", lambda: len(modes) >= len(paths), 10, live.alive)
        assert len(modes[-1]) == len(paths[-1][1].poses)
        assert not [s for _, s in status if s["errors"]], status[-1]
        # the mission's files as it goes (as `tadreamer mission` writes them)
        run = tmp_path / "out" / "mission-1"
        assert json.loads((run / "mission" / "iter-0" / "iteration.json").read_text())["index"] == 0
        assert json.loads((run / "observation" / "frames.json").read_text())["width"] == 96  # the bag's image
        # SIGINT: a clean shutdown
        node.send_signal(signal.SIGINT)
        assert node.wait(30) == 0
        assert "shut down" in live.log.read_text()


def test_a_cancel_stops_the_mission_at_its_next_decision_point_and_the_node_takes_the_next(master, tmp_path):
    import rospy
    from std_msgs.msg import Empty, String

    with live_node(tmp_path, max_iterations=5, args=("/tadreamer/cancel:=/robot/stop",)) as live:
        sample, node, paths, status = live.sample, live.node, live.paths, live.status

        def stage(name: str, mission: int = 1) -> Callable[[], bool]:
            return lambda: any(s["stage"] == name and s.get("mission") == mission for _, s in status)

        cancel = rospy.Publisher("/robot/stop", Empty, queue_size=1)  # the cancel topic, remapped
        _wait("the cancel subscription", lambda: cancel.get_num_connections() > 0, 30, live.alive)
        live.instruction.publish(String(data=sample.instruction))
        _wait("the mission to start", stage("started"), 30, live.alive)
        live.play("-u", "1.0").wait(60)
        _wait("the first Path", lambda: len(paths) >= 1, 400, live.alive)
        cancel.publish(Empty())  # while iteration 0 executes
        _wait("the cancel's status", stage("cancelling"), 30, live.alive)
        live.play("-s", "1.0")  # its clouds end iteration 0: the decision point
        _wait("the cancelled mission", stage("cancelled"), 400, live.alive)
        last = next(s for _, s in status if s["stage"] == "cancelled")
        assert last["reason"] == "cancelled on the cancel topic" and last["decision"] == "stop"
        assert last["iteration"] == 0 and last["iterations"] == 1 and not last["errors"]
        assert not any(s["stage"] == "iteration" and s["iteration"] > 0 for _, s in status)  # no replan
        _wait("the empty Path", lambda: len(paths[-1][1].poses) == 0, 10, live.alive)
        assert paths[-1][1].header.frame_id == "map"
        # the node takes the next instruction
        live.instruction.publish(String(data=sample.instruction))
        _wait("the next mission", stage("started", mission=2), 30, live.alive)
        node.send_signal(signal.SIGINT)
        assert node.wait(30) == 0


def test_the_example_launch_file_starts_the_node_with_its_config_and_parameters(ros, tmp_path):
    env = {**os.environ, "ROS_PACKAGE_PATH": str(ROOT / "examples" / "ros"), "ROS_HOME": str(tmp_path)}
    launch = str(ROOT / "examples" / "tadreamer.launch")
    args = [launch, "config:=/robot/run.toml", "cloud:=/my/cloud"]
    run = {"env": env, "capture_output": True, "text": True, "timeout": 60, "check": True}
    line = subprocess.run(["roslaunch", "--args", "tadreamer", *args], **run).stdout
    assert "tadreamer_ros/tadreamer_node --config /robot/run.toml" in line
    assert "/odin1/cloud_raw:=/my/cloud" in line
    params = subprocess.run(["roslaunch", "--dump-params", *args], **run).stdout
    assert "/tadreamer/map_frame: map" in params
