"""The rospy layer: subscribe, copy into :class:`LiveWorld`, run missions in a worker, publish.

Everything ROS-specific is here (message classes, rospy calls); the conversions are in
:mod:`tadreamer.ros.convert`, the world in :mod:`tadreamer.ros.live_world`, the tf tree in
:mod:`tadreamer.ros.tf_buffer`. Callbacks only decode and enqueue; the mission (imagination,
calibration, planning) runs in one worker thread, so a model call never blocks a callback.
A std_msgs/Empty on the cancel topic stops the running mission at its next decision point (the
loop asks before each execution and when deciding); the node then waits for the next instruction.
"""

from __future__ import annotations

import importlib
import os
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from tadreamer.errors import ConfigError, MissingDependencyError, TadreamerError
from tadreamer.frames import make_transform, rotation_from_quaternion
from tadreamer.io.ros_messages import decode_camera_info, decode_image, decode_odometry, decode_pointcloud2
from tadreamer.io.ros_messages.tf import StampedTransform, decode_tf_message
from tadreamer.ros.convert import marker_specs, modes_json, path_poses, status_json
from tadreamer.ros.live_world import LiveWorld, LiveWorldConfig, ShutdownError
from tadreamer.types import Trajectory

__all__ = [
    "DEBIAN_DIST",
    "PARAMS",
    "ROS_PACKAGES",
    "MissionNode",
    "Topics",
    "import_rospy",
    "world_config_from_params",
]

#: Where Debian's ROS 1 Python packages live (its Python is 3.11 like the venv's).
DEBIAN_DIST = "/usr/lib/python3/dist-packages"
ROS_PACKAGES = (
    "ros-core python3-rospy python3-rosbag python3-std-msgs python3-geometry-msgs "
    "python3-nav-msgs python3-sensor-msgs python3-tf2-msgs python3-visualization-msgs"
)


def import_rospy() -> ModuleType:
    """rospy, from the environment or else from Debian's dist-packages (appended to ``sys.path``,
    so the venv's own packages still win); MissingDependencyError with the apt line otherwise."""
    try:
        return importlib.import_module("rospy")
    except ImportError:
        pass
    if os.path.isdir(DEBIAN_DIST) and DEBIAN_DIST not in sys.path:
        sys.path.append(DEBIAN_DIST)
        try:
            return importlib.import_module("rospy")
        except ImportError:
            pass
    raise MissingDependencyError(
        "`tadreamer ros` needs ROS 1's rospy; on Debian 12: sudo apt-get install " + ROS_PACKAGES
    )


@dataclass(frozen=True)
class Topics:
    """Default topic names (remap them with ROS's ``from:=to`` or a launch file's <remap>)."""

    cloud: str = "/odin1/cloud_raw"
    image: str = "/odin1/image_undistort"
    odometry: str = "/odin1/odometry"
    camera_info: str = "/odin1/camera_info"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    instruction: str = "/tadreamer/instruction"
    cancel: str = "/tadreamer/cancel"
    path: str = "/tadreamer/path"
    modes: str = "/tadreamer/modes"
    status: str = "/tadreamer/status"
    markers: str = "/tadreamer/markers"


#: Warnings and errors a status message carries (the newest; the log has them all).
KEPT = 20
#: The reason a cancelled mission stops with (its ``decision.reason``).
CANCELLED = "cancelled on the cancel topic"

#: ``run(world, instruction, on_iteration, stop)``: ``stop()`` is the loop's ``stop`` (a reason
#: once a cancel came, else None).
MissionRunner = Callable[[LiveWorld, str, Callable[[Any], None], Callable[[], str | None]], Any]


class MissionNode:
    """One ROS node: a :class:`LiveWorld` fed by the subscriptions and one mission at a time.

    ``run_mission(world, instruction, on_iteration, stop)`` runs a whole mission (the CLI builds it
    from the run config: the imaginer, the robot, the loop's settings) and asks ``stop()`` at each
    decision point: :data:`CANCELLED` once a cancel came for this mission, else None."""

    def __init__(self, rospy: ModuleType, run_mission: MissionRunner, config: LiveWorldConfig) -> None:
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry, Path
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2
        from std_msgs.msg import Empty, String
        from tf2_msgs.msg import TFMessage
        from visualization_msgs.msg import Marker, MarkerArray

        self.rospy = rospy
        self._run = run_mission
        self._msg = {"Path": Path, "PoseStamped": PoseStamped, "String": String, "Marker": Marker,
                     "MarkerArray": MarkerArray}  # fmt: skip
        self.topics = Topics()
        self.world = LiveWorld(config, publish=self._publish_command, report=self._report)
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._iteration: int | None = None
        self._stage = "waiting for an instruction"
        self._warnings: list[str] = []
        self._errors: list[str] = []
        self._route: Any = None
        self._missions = 0
        self._cancel = threading.Event()  # set by a cancel, for the running mission only
        t = self.topics
        self._pub_path = rospy.Publisher(t.path, Path, queue_size=1, latch=True)
        self._pub_modes = rospy.Publisher(t.modes, String, queue_size=1, latch=True)
        self._pub_status = rospy.Publisher(t.status, String, queue_size=10, latch=True)
        self._pub_markers = rospy.Publisher(t.markers, MarkerArray, queue_size=1, latch=True)
        big = 2**24
        self._subs = [
            rospy.Subscriber(t.cloud, PointCloud2, self._on_cloud, queue_size=10, buff_size=big),
            rospy.Subscriber(t.image, Image, self._on_image, queue_size=1, buff_size=big),
            rospy.Subscriber(t.odometry, Odometry, self._on_odometry, queue_size=100),
            rospy.Subscriber(t.camera_info, CameraInfo, self._on_camera_info, queue_size=1),
            rospy.Subscriber(t.tf, TFMessage, self._on_tf, callback_args=False, queue_size=100),
            rospy.Subscriber(t.tf_static, TFMessage, self._on_tf, callback_args=True, queue_size=100),
            rospy.Subscriber(t.instruction, String, self._on_instruction, queue_size=1),
            rospy.Subscriber(t.cancel, Empty, self._on_cancel, queue_size=1),
        ]
        self._report("waiting for an instruction")

    # ------------------------------------------------------------------ callbacks

    def _on_cloud(self, msg: Any) -> None:
        try:
            decoded = decode_pointcloud2(msg)
        except TadreamerError as exc:
            self._report(None, warning=f"{self.topics.cloud}: {exc}")
            return
        self.world.add_cloud(decoded.stamp_ns, decoded.frame_id, decoded.cloud.points)

    def _on_image(self, msg: Any) -> None:
        try:
            image = decode_image(msg)
        except TadreamerError as exc:
            self._report(None, warning=f"{self.topics.image}: {exc}")
            return
        if image.kind == "color":
            self.world.add_image(image.stamp_ns, image.frame_id, image.array)

    def _on_camera_info(self, msg: Any) -> None:
        try:
            info = decode_camera_info(msg)
        except TadreamerError as exc:
            self._report(None, warning=f"{self.topics.camera_info}: {exc}")
            return
        self.world.add_camera_info(info.frame_id, info.intrinsics)

    def _on_odometry(self, msg: Any) -> None:
        try:
            s = decode_odometry(msg)
        except TadreamerError as exc:
            self._report(None, warning=f"{self.topics.odometry}: {exc}")
            return
        T = make_transform(rotation_from_quaternion(np.array(s.orientation_xyzw)), s.position)
        self.world.add_odometry(
            StampedTransform(s.frame_id, s.child_frame_id, s.stamp_ns, T), np.array(s.linear_velocity)
        )

    def _on_tf(self, msg: Any, static: bool) -> None:
        try:
            transforms = decode_tf_message(msg)
        except TadreamerError as exc:
            self._report(None, warning=f"{self.topics.tf_static if static else self.topics.tf}: {exc}")
            return
        for tr in transforms:
            self.world.add_transform(tr, static)

    def _on_instruction(self, msg: Any) -> None:
        text = str(msg.data).strip()
        with self._lock:
            busy = self._worker is not None and self._worker.is_alive()
        if not text:
            self._report(None, warning="an empty instruction was ignored")
            return
        if busy:
            self._report(None, warning=f"a mission is running; instruction {text!r} ignored")
            return
        self.world.start_mission()
        self._cancel.clear()
        worker = threading.Thread(target=self._mission, args=(text,), name="tadreamer-mission", daemon=True)
        with self._lock:
            self._missions += 1
            self._warnings, self._errors, self._iteration, self._route = [], [], None, None
            self._worker = worker
        worker.start()

    def _on_cancel(self, msg: Any) -> None:
        """Stop the running mission at its next decision point (it says so on the status topic)."""
        with self._lock:
            busy = self._worker is not None and self._worker.is_alive()
        if not busy:
            self._report(None, warning="no mission is running; the cancel was ignored")
            return
        self._cancel.set()
        self._report("cancelling", reason="cancel received: the mission stops at its next decision point")

    def _stop_requested(self) -> str | None:
        return CANCELLED if self._cancel.is_set() else None

    # ------------------------------------------------------------------ the worker

    def _mission(self, instruction: str) -> None:
        self._report("started", instruction=instruction)
        try:
            result = self._run(self.world, instruction, self._on_iteration, self._stop_requested)
        except ShutdownError:
            return
        except TadreamerError as exc:
            self._report("failed", error=str(exc))
            return
        except Exception as exc:  # a bug must not take the node down: report it, keep serving
            self.rospy.logerr(traceback.format_exc())
            self._report("failed", error=f"{type(exc).__name__}: {exc}")
            return
        cancelled = result.decision.reason == CANCELLED
        if cancelled:  # nothing more to follow: an empty Path (and no modes) tells the controller
            self._publish_empty_path()
        self._report(
            "cancelled" if cancelled else "done", decision=result.decision.action,
            reason=result.decision.reason, iterations=len(result.iterations),
        )  # fmt: skip

    def _on_iteration(self, it: Any) -> None:
        self._iteration = it.index
        self._route = it.route
        for w in it.warnings:
            self._report(None, warning=w)
        self._report(
            "iteration", plan_error=it.plan_error, stopped_by=it.stopped_by, until_s=it.until,
            seconds=it.seconds,
        )  # fmt: skip
        self._publish_markers(it.command)

    # ------------------------------------------------------------------ publishing

    def _publish_command(self, trajectory: Trajectory, start_ns: int) -> None:
        Path, PoseStamped = self._msg["Path"], self._msg["PoseStamped"]
        frame = self.world.config.map_frame
        path = Path()
        path.header.frame_id = frame
        path.header.stamp = _time(self.rospy, start_ns)
        for p in path_poses(trajectory, start_ns):
            pose = PoseStamped()
            pose.header.frame_id = frame
            pose.header.stamp = _time(self.rospy, p.stamp_ns)
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p.position
            o = pose.pose.orientation
            o.x, o.y, o.z, o.w = p.orientation_xyzw
            path.poses.append(pose)
        self._pub_modes.publish(self._msg["String"](data=modes_json(trajectory)))
        self._pub_path.publish(path)
        self._publish_markers(trajectory)

    def _publish_empty_path(self) -> None:
        path = self._msg["Path"]()
        path.header.frame_id = self.world.config.map_frame
        path.header.stamp = self.rospy.Time.now()
        self._pub_modes.publish(self._msg["String"](data="[]"))
        self._pub_path.publish(path)
        self._route = None  # the markers go too
        self._publish_markers(None)

    def _publish_markers(self, trajectory: Trajectory | None) -> None:
        Marker, MarkerArray = self._msg["Marker"], self._msg["MarkerArray"]
        shapes = {"sphere": Marker.SPHERE, "cube": Marker.CUBE, "cylinder": Marker.CYLINDER}
        out = MarkerArray()
        clear = Marker()
        clear.action = Marker.DELETEALL
        out.markers.append(clear)
        stamp = self.rospy.Time.now()
        for spec in marker_specs(trajectory, self._route):
            m = Marker()
            m.header.frame_id = self.world.config.map_frame
            m.header.stamp = stamp
            m.ns, m.id, m.type, m.action = spec.ns, spec.id, shapes[spec.kind], Marker.ADD
            m.pose.position.x, m.pose.position.y, m.pose.position.z = spec.position
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = spec.scale
            m.color.r, m.color.g, m.color.b, m.color.a = spec.color
            m.text = spec.text
            out.markers.append(m)
        self._pub_markers.publish(out)

    def _report(self, stage: str | None, *, warning: str | None = None, error: str | None = None,
                **extra: Any) -> None:  # fmt: skip
        """Publish the status (``stage`` None: keep the current one); warnings and errors
        accumulate per mission (the newest 20 are sent)."""
        with self._lock:
            if stage is not None:
                self._stage = stage
            if warning is not None:
                self._warnings = [*self._warnings[-(KEPT - 1) :], warning]
                self.rospy.logwarn(warning)
            if error is not None:
                self._errors = [*self._errors[-(KEPT - 1) :], error]
                self.rospy.logerr(error)
            w = self.world if hasattr(self, "world") else None
            doc = status_json(
                self._stage, self._iteration, self._warnings, self._errors,
                mission=self._missions, clouds_received=w.clouds_received if w else 0,
                clouds_dropped=w.clouds_dropped if w else 0,
                last_cloud_stamp=None if w is None or w.last_cloud_stamp_ns is None
                else w.last_cloud_stamp_ns / 1e9, **extra,
            )  # fmt: skip
        if hasattr(self, "_pub_status"):
            self._pub_status.publish(self._msg["String"](data=doc))

    # ------------------------------------------------------------------ life cycle

    def spin(self) -> None:
        """Serve until rospy shuts down (SIGINT), then end the worker's waits and join it."""
        self.rospy.on_shutdown(self.world.stop)
        self.rospy.spin()
        self.world.stop()
        with self._lock:
            worker = self._worker
        if worker is not None:
            worker.join(timeout=10.0)


#: The node's private parameters: name → (LiveWorldConfig field, type).
PARAMS = {
    "~map_frame": ("map_frame", str),
    "~camera_frame": ("camera_frame", str),
    "~execute_timeout_s": ("execute_timeout_s", float),
    "~observe_timeout_s": ("observe_timeout_s", float),
    "~tf_tolerance_s": ("tolerance_s", float),
    "~queue": ("queue", int),
}


def world_config_from_params(get_param: Callable[[str, Any], Any]) -> LiveWorldConfig:
    """The :class:`LiveWorldConfig` from the private parameters (each optional); a bad value is a
    ConfigError naming the parameter."""
    defaults = LiveWorldConfig()
    values: dict[str, Any] = {}
    for name, (key, kind) in PARAMS.items():
        value = get_param(name, getattr(defaults, key))
        try:
            if kind is str:
                if not isinstance(value, str):
                    raise ValueError
                values[key] = value.lstrip("/")
            else:
                if isinstance(value, bool):
                    raise ValueError
                number = kind(value)
                if not number > 0 or number != number:
                    raise ValueError
                values[key] = number
        except (TypeError, ValueError):
            what = "a frame name" if kind is str else "a number > 0"
            raise ConfigError(f"parameter {name}: must be {what}, got {value!r}") from None
    if not values["map_frame"]:
        raise ConfigError("parameter ~map_frame: must not be empty")
    return LiveWorldConfig(**values)


def _time(rospy: ModuleType, stamp_ns: int) -> Any:
    return rospy.Time(int(stamp_ns) // 1_000_000_000, int(stamp_ns) % 1_000_000_000)


def ros_argv(args: Sequence[str]) -> list[str]:
    """The ROS arguments among ``args`` (``name:=value``, ``__name:=x``, ``_param:=v``)."""
    return [a for a in args if ":=" in a]
