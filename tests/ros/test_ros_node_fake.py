"""The rospy layer's wiring with a stand-in rospy and message classes (runs without ROS): messages
in (rosbags-built, as a bag holds them) → LiveWorld → a mission → Path, modes, markers, status."""

from __future__ import annotations

import json
import sys
import types
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from tadreamer.frames import M_START_CAM, make_transform
from tadreamer.io.ros_messages.tf import StampedTransform, build_tf_message
from tadreamer.io.rosbag_writer import MessageFactory
from tadreamer.ros.live_world import LiveWorldConfig
from tadreamer.types import Event, Mode, Trajectory, Waypoint, Waypoints

S = 1_000_000_000


class Msg:
    """A message stand-in: keyword fields, and any other field made on first use."""

    def __init__(self, **fields: Any) -> None:
        self.__dict__.update(fields)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        value = Msg()
        setattr(self, name, value)
        return value


class PathMsg(Msg):
    def __init__(self, **fields: Any) -> None:
        super().__init__(poses=[], **fields)


class MarkerArrayMsg(Msg):
    def __init__(self, **fields: Any) -> None:
        super().__init__(markers=[], **fields)


class MarkerMsg(Msg):
    SPHERE, CUBE, CYLINDER, ADD, DELETEALL = 2, 1, 3, 0, 3


class FakeTime:
    def __init__(self, secs: int = 0, nsecs: int = 0) -> None:
        self.secs, self.nsecs = secs, nsecs

    def to_nsec(self) -> int:
        return self.secs * S + self.nsecs

    @staticmethod
    def now() -> FakeTime:
        return FakeTime()


class FakeRospy(types.ModuleType):
    def __init__(self) -> None:
        super().__init__("rospy")
        self.published: dict[str, list[Any]] = {}
        self.callbacks: dict[str, tuple[Any, Any]] = {}
        self.logs: list[str] = []

    def Publisher(self, topic: str, cls: Any, queue_size: int = 1, latch: bool = False) -> Any:
        box = self.published.setdefault(topic, [])
        return types.SimpleNamespace(publish=box.append)

    def Subscriber(self, topic: str, cls: Any, callback: Any, callback_args: Any = None, **kw: Any) -> Any:
        self.callbacks[topic] = (callback, callback_args)
        return object()

    Time = FakeTime

    def logwarn(self, text: str) -> None:
        self.logs.append(text)

    logerr = logwarn

    def feed(self, topic: str, msg: Any) -> None:
        callback, extra = self.callbacks[topic]
        callback(msg) if extra is None else callback(msg, extra)


@pytest.fixture
def fake_ros(monkeypatch):
    rospy = FakeRospy()
    modules = {
        "geometry_msgs.msg": {"PoseStamped": Msg},
        "nav_msgs.msg": {"Odometry": Msg, "Path": PathMsg},
        "sensor_msgs.msg": {"CameraInfo": Msg, "Image": Msg, "PointCloud2": Msg},
        "std_msgs.msg": {"Empty": Msg, "String": Msg},
        "tf2_msgs.msg": {"TFMessage": Msg},
        "visualization_msgs.msg": {"Marker": MarkerMsg, "MarkerArray": MarkerArrayMsg},
    }
    for name, classes in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(classes)
        monkeypatch.setitem(sys.modules, name, module)
    return rospy


def command() -> Trajectory:
    n = 6
    t = np.linspace(0.0, 2.5, n)
    p = np.stack([t, np.zeros(n), np.zeros(n)], axis=1)
    modes = (Mode.GROUND,) * 3 + (Mode.AIR,) * 3
    events = (None, None, None, Event.TAKEOFF, None, None)
    return Trajectory(t, p, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), modes, events)


def test_messages_in_a_mission_and_its_path_modes_markers_and_status_out(fake_ros):
    from tadreamer.ros.node import MissionNode

    seen: list[Any] = []

    def mission(world: Any, instruction: str, on_iteration: Any, stop: Any) -> Any:
        seen.append(world.observe())
        done = world.execute(command(), 1.0)
        record = {"index": 0, "route": None, "warnings": ("a note",), "plan_error": None,
                  "stopped_by": "horizon", "until": 1.0, "seconds": {}, "command": command()}  # fmt: skip
        on_iteration(types.SimpleNamespace(**record))
        decision = types.SimpleNamespace(action="stop", reason="test")
        return types.SimpleNamespace(decision=decision, iterations=[done])

    node = MissionNode(fake_ros, mission, LiveWorldConfig(execute_timeout_s=0.5, poll_s=0.01))
    f = MessageFactory(get_typestore(Stores.ROS1_NOETIC))
    base_cam = make_transform(M_START_CAM, [0.04, 0.0, 0.12])
    static = [
        StampedTransform("base", "camera", 0, base_cam),
        StampedTransform("base", "lidar", 0, np.eye(4)),
        StampedTransform("map", "odom", 0, make_transform(None, [10.0, 0.0, 0.0])),
    ]
    fake_ros.feed("/tf_static", build_tf_message(f, static))
    for k in range(40):  # 0.1 s apart, 1 m/s along x
        fake_ros.feed("/odin1/odometry", f.odometry(k * S // 10, "odom", "base", [k / 10, 0.0, 0.0],
                                                     (0, 0, 0, 1), (1.0, 0, 0)))  # fmt: skip
    rgb = np.zeros((4, 6, 3), np.uint8)
    fake_ros.feed("/odin1/image_undistort", f.image(rgb, "rgb8", S, "camera"))
    cloud = {a: np.array([1.0, 2.0], np.float32) for a in "xyz"}
    fake_ros.feed("/odin1/cloud_raw", f.pointcloud2(cloud, S, "lidar"))
    fake_ros.feed("/tadreamer/instruction", Msg(data="go"))
    worker = node._worker
    assert worker is not None
    worker.join(10.0)
    # the observation: the cloud through map ← lidar, the camera's body pose at its stamp
    np.testing.assert_allclose(seen[0].cloud_in_world(), [[12.0, 1.0, 1.0], [13.0, 2.0, 2.0]], atol=1e-6)
    np.testing.assert_allclose(seen[0].T_world_body[:3, 3], [11.04, 0.0, 0.12], atol=1e-9)
    # the Path: map frame, stamped from the robot's clock at the command's start, modes aligned
    path = fake_ros.published["/tadreamer/path"][-1]
    assert path.header.frame_id == "map" and path.header.stamp.to_nsec() == S
    assert [p.header.stamp.to_nsec() for p in path.poses] == [S + k * S // 2 for k in range(6)]
    assert path.poses[3].pose.position.x == pytest.approx(1.5)
    modes = json.loads(fake_ros.published["/tadreamer/modes"][-1].data)
    assert modes == ["ground"] * 3 + ["air"] * 3 and len(modes) == len(path.poses)
    markers = fake_ros.published["/tadreamer/markers"][-1].markers
    assert markers[0].action == MarkerMsg.DELETEALL and [m.ns for m in markers[1:]] == ["takeoff"]
    status = [json.loads(m.data) for m in fake_ros.published["/tadreamer/status"]]
    stages = [s["stage"] for s in status]
    assert stages[0] == "waiting for an instruction" and stages[-1] == "done"
    assert {"started", "observing", "executing", "iteration"} <= set(stages)
    assert "a note" in status[-1]["warnings"] and status[-1]["iteration"] == 0 and not status[-1]["errors"]


def test_a_bad_message_is_a_warning_and_a_failing_mission_a_status_error(fake_ros):
    from tadreamer.errors import ValidationError
    from tadreamer.ros.node import MissionNode

    def mission(world: Any, instruction: str, on_iteration: Any, stop: Any) -> Any:
        raise ValidationError("the imagined reconstruction has no valid depth")

    node = MissionNode(fake_ros, mission, LiveWorldConfig())
    bad = Msg(height=1, width=1, point_step=12, row_step=12, fields=[], is_bigendian=False, data=b"",
              header=Msg(stamp=fake_ros.Time(1, 0), frame_id="lidar"))  # fmt: skip
    fake_ros.feed("/odin1/cloud_raw", bad)
    fake_ros.feed("/tadreamer/instruction", Msg(data="go"))
    node._worker.join(10.0)
    last = json.loads(fake_ros.published["/tadreamer/status"][-1].data)
    assert last["stage"] == "failed" and last["errors"] == ["the imagined reconstruction has no valid depth"]
    assert any("/odin1/cloud_raw" in line and "no x/y/z field" in line for line in fake_ros.logs)
    # the node goes on: the next instruction starts another mission
    fake_ros.feed("/tadreamer/instruction", Msg(data="again"))
    node._worker.join(10.0)
    assert json.loads(fake_ros.published["/tadreamer/status"][-1].data)["mission"] == 2


def test_a_cancel_stops_the_mission_at_its_next_decision_point_and_the_node_waits_for_the_next(fake_ros):
    import threading

    from tadreamer.ros.node import CANCELLED, MissionNode

    at_decision = threading.Event()
    go_on = threading.Event()
    asked: list[str | None] = []

    route = Waypoints("world", (Waypoint(0.0, [0, 0, 0]), Waypoint(1.0, [1, 0, 0])))

    def result(reason: str, iterations: int) -> Any:
        decision = types.SimpleNamespace(action="stop", reason=reason)
        return types.SimpleNamespace(decision=decision, iterations=[None] * iterations)

    def mission(world: Any, instruction: str, on_iteration: Any, stop: Any) -> Any:
        """Decision points as the loop has them: each iteration ends by asking ``stop()``."""
        for k in range(50):
            record = {"index": k, "route": route, "warnings": (), "plan_error": None, "stopped_by": "horizon",
                      "until": 1.0, "seconds": {}, "command": None}  # fmt: skip
            on_iteration(types.SimpleNamespace(**record))
            asked.append(stop())
            if asked[-1] is not None:
                return result(asked[-1], k + 1)
            if k == 1:
                at_decision.set()
                go_on.wait(10.0)
        return result("ran out", 50)

    node = MissionNode(fake_ros, mission, LiveWorldConfig())
    assert "/tadreamer/cancel" in fake_ros.callbacks  # subscribed by default (remappable as the others)
    fake_ros.feed("/tadreamer/cancel", Msg())  # nothing runs: ignored, said so
    status = fake_ros.published["/tadreamer/status"]
    assert "no mission is running; the cancel was ignored" in json.loads(status[-1].data)["warnings"]
    fake_ros.feed("/tadreamer/instruction", Msg(data="go"))
    assert at_decision.wait(10.0)
    fake_ros.feed("/tadreamer/cancel", Msg())  # while iteration 1 executes
    assert [m.ns for m in fake_ros.published["/tadreamer/markers"][-1].markers[1:]] == ["waypoints"] * 2
    cancelling = json.loads(status[-1].data)
    assert cancelling["stage"] == "cancelling" and "next decision point" in cancelling["reason"]
    go_on.set()
    node._worker.join(10.0)
    assert asked == [None, None, CANCELLED]  # the next decision point stopped it, not a later one
    last = json.loads(status[-1].data)
    assert last["stage"] == "cancelled" and last["reason"] == CANCELLED and last["iterations"] == 3
    assert not last["errors"]
    path = fake_ros.published["/tadreamer/path"][-1]  # nothing more to follow
    assert path.poses == [] and path.header.frame_id == "map"
    assert json.loads(fake_ros.published["/tadreamer/modes"][-1].data) == []
    markers = fake_ros.published["/tadreamer/markers"][-1].markers
    assert [m.action for m in markers] == [MarkerMsg.DELETEALL]  # cleared
    # the node waits for the next instruction; that mission is not cancelled by the old cancel
    asked.clear()
    at_decision.clear()
    fake_ros.feed("/tadreamer/instruction", Msg(data="again"))
    assert at_decision.wait(10.0)
    node._worker.join(10.0)
    assert asked[:2] == [None, None] and len(asked) == 50
    assert json.loads(status[-1].data)["stage"] == "done" and json.loads(status[-1].data)["mission"] == 2
